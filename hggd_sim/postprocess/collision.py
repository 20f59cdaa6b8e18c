"""Checks against the observed cloud: HGGD's finger boxes and the open gripper's exact boxes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hggd_sim.detectors.gripper_cloud import gripper_box_point_counts
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.gripper_collision import FingerBoxSpec, point_cloud_collisions
from hggd_sim.postprocess.candidates import Candidates, StageContext
from hggd_sim.postprocess.stage import CheckStage


@dataclass(frozen=True)
class CloudCollisionSettings:
    """Attributes: min_points_between, observed points required between the jaws (HGGD: > 2)."""

    min_points_between: int = 3

    def validate(self) -> None:
        if self.min_points_between < 0:
            raise ConfigError("", "min_points_between", f"must be >= 0, got {self.min_points_between}")


class CloudCollision(CheckStage):
    """HGGD's check at the jaw width: no observed point in the 2F-85-sized finger boxes and
    the approach corridor, at least ``min_points_between`` points between the jaws
    (:func:`~hggd_sim.grasp.gripper_collision.point_cloud_collisions`)."""

    name = "cloud_collision"
    Settings = CloudCollisionSettings

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        if len(cands) == 0:
            return np.zeros(0, dtype=bool)
        found = point_cloud_collisions(
            cands.T, cands.width_m, ctx.points, FingerBoxSpec.for_gripper(ctx.gripper), gripper=ctx.gripper
        )
        return found.accepted(self.settings.min_points_between)


class OpenGripper(CheckStage):
    """No observed point inside the 2F-85's exact boxes fully open, as it approaches
    (:func:`~hggd_sim.detectors.gripper_cloud.gripper_box_point_counts`)."""

    name = "open_gripper"

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        if len(cands) == 0:
            return np.zeros(0, dtype=bool)
        return (
            gripper_box_point_counts(
                cands.T, ctx.gripper.max_width_m, ctx.points, ctx.tree, gripper=ctx.gripper
            )
            == 0
        )
