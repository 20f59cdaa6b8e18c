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
5. ``score = quality + top_down_weight * cos(approach angle from vertical)``; the grasps
   with a positive quality are its raw grasps (``last_contact_m`` their extents). The
   policy's pipeline (:mod:`hggd_sim.postprocess`, by default the execution region, the
   table, HGGD's cloud check, the open gripper's boxes, NMS and the best 50) does the rest.

``rng`` (seed choice and approach phases) is its only source of randomness; RGB is unused.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hggd_sim.detectors.base import DetectorError, StageTimer
from hggd_sim.detectors.cloud import CloudSettings, observed_cloud
from hggd_sim.detectors.cloud_candidates import CandidateSettings, cloud_candidates
from hggd_sim.detectors.filters import ExecutionLimits, angle_from_vertical
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.render.observation import Observation


@dataclass(frozen=True)
class AntipodalSettings:
    """Settings of the ``antipodal`` detector (see the module docstring).

    Attributes:
        cloud: cloud preparation (voxel size, normals, height band).
        candidates: seeds, approaches and the jaw-profile geometry.
        limits: the workspace and table of the cloud crop, and the approach cone the seeds
            aim within.
        top_down_weight: ranking weight of cos(approach angle from vertical).
    """

    cloud: CloudSettings = field(default_factory=CloudSettings)
    candidates: CandidateSettings = field(default_factory=CandidateSettings)
    limits: ExecutionLimits = field(default_factory=ExecutionLimits)
    top_down_weight: float = 0.2


class AntipodalDetector:
    """Antipodal grasps on the observed point cloud (non-privileged), for the gripper handed
    over by :meth:`bind_gripper`."""

    name = "antipodal"
    privileged = False
    Settings = AntipodalSettings

    def __init__(self, settings: AntipodalSettings | None = None) -> None:
        self.settings = settings if settings is not None else AntipodalSettings()
        self.last_timings: dict[str, float] = {}
        self.last_contact_m: np.ndarray | None = None
        self.gripper: GripperModel | None = None

    def bind_gripper(self, gripper: GripperModel) -> None:
        """Sample for ``gripper``'s pads and stroke from now on."""
        self.gripper = gripper

    def detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        if self.gripper is None:
            raise DetectorError("antipodal: call bind_gripper(gripper) before detect")
        s, timer = self.settings, StageTimer()
        with timer.stage("cloud"):
            cloud = observed_cloud(obs, s.cloud, s.limits)
        with timer.stage("candidates"):
            cand = cloud_candidates(cloud, s.candidates, s.limits, self.gripper, rng)
        keep = cand.quality > 0.0
        T, quality = cand.T_world_grasp[keep], cand.quality[keep]
        score = quality + s.top_down_weight * np.cos(angle_from_vertical(T))
        #: The contact widths of the last call's raw grasps (the pipeline's table check).
        self.last_contact_m = cand.extent_m[keep]
        self.last_timings = timer.timings
        return Grasps(T, cand.width_m[keep], score)
