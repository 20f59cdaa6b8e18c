"""Where the UR5e + 2F-85 can execute a grasp: the approach cone and workspace, and the table.

Both wrap :mod:`hggd_sim.detectors.filters`; their settings make up the pipeline's
:class:`~hggd_sim.detectors.filters.ExecutionLimits`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hggd_sim.detectors.filters import (
    DEFAULT_WORKSPACE_XY_M,
    ExecutionLimits,
    execution_mask,
    lift_to_clear_table,
    lowest_fingertip_z,
    table_free,
)
from hggd_sim.postprocess.candidates import Candidates, StageContext
from hggd_sim.postprocess.stage import CheckStage, Stage, StageOutput

#: Heights within this of the table clearance count as clear (a lifted grasp lands on it).
HEIGHT_TOL_M = 1e-9


@dataclass(frozen=True)
class RegionSettings:
    """Attributes:
    max_approach_deg: largest angle between the approach and straight down, degrees.
    workspace_xy_m: the convex polygon (x, y) grasp centres lie in, counter-clockwise, metres.
    """

    max_approach_deg: float = ExecutionLimits.max_approach_deg
    workspace_xy_m: tuple[tuple[float, float], ...] = DEFAULT_WORKSPACE_XY_M

    def validate(self) -> None:
        ExecutionLimits(max_approach_deg=self.max_approach_deg, workspace_xy_m=self.workspace_xy_m).validate()


class ExecutionRegion(CheckStage):
    """Keeps grasps whose approach is within the cone and whose centre is in the workspace."""

    name = "execution_region"
    Settings = RegionSettings

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        s = self.settings
        limits = ExecutionLimits(max_approach_deg=s.max_approach_deg, workspace_xy_m=s.workspace_xy_m)
        return execution_mask(cands.T, limits)


@dataclass(frozen=True)
class TableSettings:
    """Attributes:
    table_clearance_m: the fingertips stay this far above the table top while closing.
    pad_contact_margin_m: a grasp moved back keeps its contacts this far behind the fingertips.
    """

    table_clearance_m: float = ExecutionLimits.table_clearance_m
    pad_contact_margin_m: float = ExecutionLimits.pad_contact_margin_m

    def validate(self) -> None:
        ExecutionLimits(
            table_clearance_m=self.table_clearance_m, pad_contact_margin_m=self.pad_contact_margin_m
        ).validate()


class TableClearance(Stage):
    """Moves grasps whose fingertips would close under the table top (+ clearance) back along
    their approach, as far as the contacts stay on the pads; drops those it cannot lift and
    those with a 2F-85 box under the table, at the jaw width or fully open."""

    name = "table_clearance"
    Settings = TableSettings

    def _limits(self, ctx: StageContext) -> ExecutionLimits:
        s = self.settings
        return ExecutionLimits(
            table_top_z=ctx.limits.table_top_z,
            table_clearance_m=s.table_clearance_m,
            pad_contact_margin_m=s.pad_contact_margin_m,
        )

    def apply(self, cands: Candidates, ctx: StageContext) -> StageOutput:
        limits = self._limits(ctx)
        T, clear = lift_to_clear_table(cands.T, cands.contact_m, limits, ctx.gripper)
        clear[clear] = table_free(T[clear], cands.width_m[clear], limits, ctx.gripper)
        lifted = cands.with_(T=T)
        return StageOutput(lifted[clear], cands[~clear].grasps)

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        limits = self._limits(ctx)
        tip = lowest_fingertip_z(cands.T, cands.contact_m, ctx.gripper)
        above = tip >= limits.table_top_z + limits.table_clearance_m - HEIGHT_TOL_M
        return above & table_free(cands.T, cands.width_m, limits, ctx.gripper)
