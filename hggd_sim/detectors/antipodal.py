"""``antipodal``: a GPD-style geometric baseline that sees only the depth image.

Steps (all vectorised; the candidate geometry is in :mod:`hggd_sim.detectors.cloud_candidates`):

1. the observed cloud: back-projected, cropped to the workspace above the table,
   voxelised, PCA normals facing the camera (:mod:`hggd_sim.detectors.cloud`);
2. ``n_seeds`` contact points drawn at random among the flat ones whose normal leaves an
   approach within the execution cone; the closing axis runs along the seed's normal, and
   ``n_approach`` approaches about it are spread ``approach_step_deg`` apart around the
   one closest to straight down (with a random phase per seed);
3. per candidate, the cloud points in the jaws' sweep give the object's top and its extent
   along the closing axis: the centre is ``depth_offset_m`` below the top, midway along
   the extent; the width is the extent plus ``width_margin_m`` (at most 85 mm);
4. the antipodal quality ``clip(1.1 - mu, 0, 1)``, with mu the tangent of the worse of the
   two contact angles; each contact's angle is the mean angle between the closing axis
   and the normals (facing that jaw) of the flat points at that end of the extent. A single
   view never shows both sides of a convex object, so a far contact whose side faces away
   from the camera counts as hidden: the quality is then ``hidden_far_weight`` times that
   of the near contact alone. A far side facing the camera without points facing the jaw
   (a slope, not a wall) gets 0. The quality is scaled by the pads' support;
5. execution filters (:mod:`hggd_sim.detectors.filters`: approach cone, workspace,
   fingertips above the table, moved back along the approach where needed; no gripper box
   under the table), then HGGD's cloud check (:func:`point_cloud_collisions` with the
   2F-85's pads: fingers and the approach corridor empty, at least ``min_points_between``
   points between the jaws) at the grasp width; and, as the 2F-85 approaches fully open,
   no cloud point inside its exact boxes open (:mod:`hggd_sim.detectors.gripper_cloud`:
   the open links reach 74 mm out);
6. ``score = quality + top_down_weight * cos(approach angle from vertical)``, NMS
   (:data:`DETECTOR_NMS`), the best ``max_grasps``.

``rng`` (seed choice and approach phases) is its only source of randomness; RGB is unused.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hggd_sim.detectors.base import StageTimer
from hggd_sim.detectors.cloud import CloudSettings, observed_cloud
from hggd_sim.detectors.cloud_candidates import CandidateSettings, cloud_candidates
from hggd_sim.detectors.filters import (
    ExecutionLimits,
    angle_from_vertical,
    execution_mask,
    lift_to_clear_table,
    table_free,
)
from hggd_sim.detectors.gripper_cloud import gripper_box_point_counts
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.collision import FingerBoxSpec, point_cloud_collisions
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import MAX_WIDTH_M
from hggd_sim.grasp.nms import DETECTOR_NMS, grasp_nms
from hggd_sim.render.observation import Observation


@dataclass(frozen=True)
class AntipodalSettings:
    """Settings of the ``antipodal`` detector (see the module docstring).

    Attributes:
        cloud: cloud preparation (voxel size, normals, height band).
        candidates: seeds, approaches and the jaw-profile geometry.
        limits: the execution filters (approach cone, table, workspace).
        min_points_between: cloud points required between the jaws.
        top_down_weight: ranking weight of cos(approach angle from vertical).
        max_grasps: grasps returned at most.
    """

    cloud: CloudSettings = field(default_factory=CloudSettings)
    candidates: CandidateSettings = field(default_factory=CandidateSettings)
    limits: ExecutionLimits = field(default_factory=ExecutionLimits)
    min_points_between: int = 3
    top_down_weight: float = 0.2
    max_grasps: int = 50

    def validate(self) -> None:
        if self.min_points_between < 0:
            raise ConfigError("", "min_points_between", "must be >= 0")
        if self.max_grasps < 1:
            raise ConfigError("", "max_grasps", "must be at least 1")


class AntipodalDetector:
    """Antipodal grasps on the observed point cloud (non-privileged)."""

    name = "antipodal"
    privileged = False
    Settings = AntipodalSettings

    def __init__(self, settings: AntipodalSettings | None = None) -> None:
        self.settings = settings if settings is not None else AntipodalSettings()
        self.last_timings: dict[str, float] = {}

    def detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        s, timer = self.settings, StageTimer()
        with timer.stage("cloud"):
            cloud = observed_cloud(obs, s.cloud, s.limits)
        with timer.stage("candidates"):
            cand = cloud_candidates(cloud, s.candidates, s.limits, rng)
        with timer.stage("filter"):
            T, width = cand.T_world_grasp, cand.width_m
            keep = execution_mask(T, s.limits) & (cand.quality > 0.0)
            T, width, quality, extent = T[keep], width[keep], cand.quality[keep], cand.extent_m[keep]
            T, clear = lift_to_clear_table(T, extent, s.limits)
            clear[clear] = table_free(T[clear], width[clear], s.limits)
            T, width, quality = T[clear], width[clear], quality[clear]
        with timer.stage("collision"):
            spec = FingerBoxSpec.for_2f85()
            hits = point_cloud_collisions(T, width, cloud.points, spec)
            ok = hits.accepted(s.min_points_between)
            ok[ok] = gripper_box_point_counts(T[ok], MAX_WIDTH_M, cloud.points, cloud.tree) == 0
            T, width, quality = T[ok], width[ok], quality[ok]
        with timer.stage("nms"):
            score = quality + s.top_down_weight * np.cos(angle_from_vertical(T))
            found = Grasps(T, width, score).sorted()
            result = grasp_nms(found, DETECTOR_NMS)[: s.max_grasps]
        self.last_timings = timer.timings
        return result
