"""Stricter checks on the fingers (pads and follower links), and the opening they choose.

:class:`FingerClearance` and :class:`OcclusionBand` check the fingers fully open; the
:class:`Opening` stage then sets each returned width (the jaw width plus ``margin_m``) and,
with ``search``, opens it in ``step_m`` steps until the finger stages of the pipeline pass
at that opening too (85 mm where none does: they passed fully open).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hggd_sim.detectors.gripper_cloud import FINGER_BOXES, gripper_box_point_counts, occluded_finger_points
from hggd_sim.errors import ConfigError
from hggd_sim.postprocess.candidates import MIN_WIDTH_M, Candidates, StageContext
from hggd_sim.postprocess.stage import Stage, StageOutput, split


class FingerStage(Stage):
    """A check of the fingers at an opening; ``fallback`` keeps every grasp when none passes
    (so that an episode does not end for want of a grasp the check only prefers to avoid)."""

    def clear_at(self, cands: Candidates, ctx: StageContext, opening: np.ndarray | float) -> np.ndarray:
        raise NotImplementedError

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        return self.clear_at(cands, ctx, ctx.gripper.max_width_m)

    def apply(self, cands: Candidates, ctx: StageContext) -> StageOutput:
        keep = self.check(cands, ctx)
        if self.settings.fallback and not keep.any():
            keep[:] = True
        return split(cands, keep)


def _positive(value: float, field: str) -> None:
    if not value > 0.0:
        raise ConfigError("", field, f"must be > 0, got {value}")


@dataclass(frozen=True)
class ClearanceSettings:
    """Attributes:
    clearance_m: no observed point within this of a finger box, metres.
    fallback: keep every grasp when none passes.
    """

    clearance_m: float = 0.003
    fallback: bool = False

    def validate(self) -> None:
        _positive(self.clearance_m, "clearance_m")


class FingerClearance(FingerStage):
    """No observed point within ``clearance_m`` of a finger box."""

    name = "finger_clearance"
    Settings = ClearanceSettings

    def clear_at(self, cands: Candidates, ctx: StageContext, opening: np.ndarray | float) -> np.ndarray:
        if len(cands) == 0:
            return np.zeros(0, dtype=bool)
        counts = gripper_box_point_counts(
            cands.T,
            opening,
            ctx.points,
            ctx.tree,
            names=FINGER_BOXES,
            inflate_m=self.settings.clearance_m,
            gripper=ctx.gripper,
        )
        return counts == 0


@dataclass(frozen=True)
class BandSettings:
    """Attributes:
    band_m: the space this deep behind the observed surface counts as occupied, metres.
    fallback: keep every grasp when none passes.
    """

    band_m: float = 0.035
    fallback: bool = False

    def validate(self) -> None:
        _positive(self.band_m, "band_m")


class OcclusionBand(FingerStage):
    """No finger point in the unseen band just behind the observed surface
    (:func:`~hggd_sim.detectors.gripper_cloud.occluded_finger_points`)."""

    name = "occlusion_band"
    Settings = BandSettings

    def clear_at(self, cands: Candidates, ctx: StageContext, opening: np.ndarray | float) -> np.ndarray:
        if len(cands) == 0:
            return np.zeros(0, dtype=bool)
        obs = ctx.obs
        hidden = occluded_finger_points(
            cands.T,
            np.asarray(opening, dtype=np.float64),
            obs.depth_m,
            obs.K,
            obs.T_world_camera,
            self.settings.band_m,
            table_top_z=ctx.limits.table_top_z,
            gripper=ctx.gripper,
        )
        return hidden == 0


@dataclass(frozen=True)
class OpeningSettings:
    """Attributes:
    margin_m: added to each jaw width (at most 85 mm): the returned opening.
    search: open further, in ``step_m`` steps, until the pipeline's finger stages pass there.
    step_m: the search's step, metres.
    """

    margin_m: float = 0.0
    search: bool = False
    step_m: float = 0.01

    def validate(self) -> None:
        if self.margin_m < 0.0:
            raise ConfigError("", "margin_m", f"must be >= 0, got {self.margin_m}")
        _positive(self.step_m, "step_m")


class Opening(Stage):
    """Sets each grasp's width to the opening the gripper is commanded to (removes nothing)."""

    name = "opening"
    Settings = OpeningSettings

    def _fingers(self, ctx: StageContext) -> list[FingerStage]:
        return [c for c in ctx.checks if isinstance(c, FingerStage)] if self.settings.search else []

    def apply(self, cands: Candidates, ctx: StageContext) -> StageOutput:
        s = self.settings
        opening = np.clip(cands.width_m + s.margin_m, MIN_WIDTH_M, ctx.gripper.max_width_m)
        fingers = self._fingers(ctx)
        if fingers and len(cands):
            chosen = np.full(len(cands), ctx.gripper.max_width_m)
            todo = np.arange(len(cands))
            for extra in np.arange(0.0, ctx.gripper.max_width_m, s.step_m):
                trial = opening[todo] + extra
                todo, trial = todo[trial < ctx.gripper.max_width_m], trial[trial < ctx.gripper.max_width_m]
                if len(todo) == 0:
                    break
                clear = np.ones(len(todo), dtype=bool)
                for f in fingers:
                    if clear.any():
                        clear[clear] = f.clear_at(cands[todo[clear]], ctx, trial[clear])
                chosen[todo[clear]] = trial[clear]
                todo = todo[~clear]
            opening = chosen
        return StageOutput(cands.with_(width_m=opening), cands[:0].grasps)

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        """The fingers pass the pipeline's finger stages at the returned width, or it is 85 mm."""
        ok = np.ones(len(cands), dtype=bool)
        for f in self._fingers(ctx):
            ok &= f.clear_at(cands, ctx, cands.width_m)
        return ok | (cands.width_m >= ctx.gripper.max_width_m - 1e-12)
