"""``oracle``: antipodal grasps on the true meshes at the true poses, the physical ceiling.

Privileged: it reads the live scene handed over by ``bind_scene`` (object meshes, convex
hulls, poses, ``active``), never the image. Per detect call:

1. object-frame grasps of every active object, from
   :func:`hggd_sim.grasp.mesh_antipodal.sample_antipodal_grasps` (collision-free against the
   object's own hulls, also fully open). They are sampled once per (mesh hash, hull hash,
   sampling settings, ``sample_seed``) and cached in memory and on disk
   (:mod:`hggd_sim.labels.object_grasps`), drawn from
   ``SeedSequence([sample_seed, <hash>])``, so a cache hit gives the same grasps as a miss;
2. moved by the true object pose; kept if the approach is within the execution cone and
   the centre in the workspace (:mod:`hggd_sim.detectors.filters`); moved back along the
   approach where the fingertips would dip below the table top + clearance while closing;
3. ranked (below); near-duplicates (1 cm and 15 degrees) dropped, and the best
   ``candidates_per_object`` of each object kept;
4. checked exactly against every active object's world hulls and the table, at the grasp
   width and fully open (the approach), by :func:`gripper_hull_collisions`;
5. the collision-free ones, with ``object_id`` set, are its raw grasps (``last_contact_m``
   their contact widths); the policy's pipeline (``policies/oracle.toml``: the execution
   region, the table, NMS and the best 50, no check against the observed cloud, as the
   true scene's is exact) ranks them.

Ranking: ``score = q + top_down_weight * cos(theta) + height_weight_per_m * h``, where q
is the antipodal quality ``clip(1.1 - mu_min, 0, 1)`` (0.7..1 for the default friction
limit 0.4), theta the approach angle from straight down and h the height of the object's
highest hull vertex above the table. With the defaults a fully top-down approach is worth
0.25 more than one at 60 degrees, and an object 5 cm higher 0.25 more: clearing a pile from
the top disturbs the other objects least.

The ``rng`` passed to ``detect`` is not used: the result is a function of the scene.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from hggd_sim.detectors.base import DetectorError, StageTimer
from hggd_sim.detectors.filters import (
    ExecutionLimits,
    angle_from_vertical,
    execution_mask,
    lift_to_clear_table,
)
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.gripper_collision import gripper_hull_collisions
from hggd_sim.grasp.hulls import HullSet
from hggd_sim.grasp.mesh_antipodal import AntipodalConfig
from hggd_sim.grasp.nms import NmsThresholds, grasp_nms
from hggd_sim.labels.object_grasps import clear_object_grasp_cache, object_grasps  # noqa: F401
from hggd_sim.render.observation import Observation

if TYPE_CHECKING:
    from hggd_sim.scene.scene import Scene

#: Near-duplicates dropped per object before the best candidates are collision-checked,
#: so that those spread over the object instead of crowding its best spot.
_NEAR_DUPLICATES = NmsThresholds(0.01, float(np.radians(15.0)))


@dataclass(frozen=True)
class OracleSettings:
    """Settings of the ``oracle`` detector (see the module docstring).

    Attributes:
        sampling: the per-object antipodal sampler.
        sample_seed: seed of the per-object sampling (with the object's content hash).
        candidates_per_object: best-ranked grasps per object checked against the scene.
        top_down_weight: ranking weight of cos(approach angle from vertical).
        height_weight_per_m: ranking weight of the object's top height, per metre.
        limits: the execution filters.
    """

    sampling: AntipodalConfig = field(default_factory=AntipodalConfig)
    sample_seed: int = 0
    candidates_per_object: int = 200
    top_down_weight: float = 0.5
    height_weight_per_m: float = 5.0
    limits: ExecutionLimits = field(default_factory=ExecutionLimits)

    def validate(self) -> None:
        if self.candidates_per_object < 1:
            raise ConfigError("", "candidates_per_object", "must be at least 1")
        if not self.sampling.max_width_m > 0.0:
            raise ConfigError("", "sampling.max_width_m", "must be positive")


class OracleDetector:
    """Ground-truth antipodal grasps, collision-checked against the true scene."""

    name = "oracle"
    privileged = True
    Settings = OracleSettings

    def __init__(self, settings: OracleSettings | None = None) -> None:
        self.settings = settings if settings is not None else OracleSettings()
        self.scene: Scene | None = None
        self.last_timings: dict[str, float] = {}
        self.last_contact_m: np.ndarray | None = None
        self.gripper: GripperModel | None = None

    def bind_gripper(self, gripper: GripperModel) -> None:
        """Sample and check grasps for ``gripper`` from now on; its stroke must hold the
        sampler's ``max_width_m`` (ConfigError otherwise)."""
        if self.settings.sampling.max_width_m > gripper.max_width_m:
            raise ConfigError(
                "",
                "sampling.max_width_m",
                f"{self.settings.sampling.max_width_m} exceeds gripper {gripper.name!r}'s stroke "
                f"{gripper.max_width_m}",
            )
        self.gripper = gripper

    def bind_scene(self, scene: Scene) -> None:
        """Use ``scene`` (live: its current poses and ``active`` flags) from now on."""
        self.scene = scene

    def detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        if self.scene is None:
            raise DetectorError("oracle: call bind_scene(scene) before detect")
        if self.gripper is None:
            raise DetectorError("oracle: call bind_gripper(gripper) before detect")
        s, scene, timer, gripper = self.settings, self.scene, StageTimer(), self.gripper
        active = scene.active_indices()
        with timer.stage("object_grasps"):
            local = [
                object_grasps(scene.objects[i], s.sampling, s.sample_seed, gripper=gripper) for i in active
            ]
        with timer.stage("place_and_filter"):
            candidates = [self._candidates(scene, i, g, gripper) for i, g in zip(active, local)]
            found = Grasps.concatenate([c for c in candidates if c is not None])
        with timer.stage("collision"):
            if len(found):
                hulls = HullSet.from_vertices([h for i in active for h in scene.object_hulls_world(i)])
                found = found[self._collision_free(found, hulls, gripper)]
        found = found.sorted()
        #: The contact widths of the last call's raw grasps (the pipeline's table check).
        self.last_contact_m = np.maximum(found.width_m - s.sampling.width_margin_m, 0.0)
        self.last_timings = timer.timings
        return found

    def _candidates(self, scene: Scene, i: int, local: Grasps, gripper: GripperModel) -> Grasps | None:
        """The best ranked, executable placements of object i's grasps, or None."""
        s = self.settings
        if len(local) == 0:
            return None
        T = scene.object_pose(i) @ local.T_world_grasp
        keep = execution_mask(T, s.limits)
        T, width, quality = T[keep], local.width_m[keep], local.score[keep]
        contact_width = np.maximum(width - s.sampling.width_margin_m, 0.0)
        T, clear = lift_to_clear_table(T, contact_width, s.limits, gripper)
        T, width, quality = T[clear], width[clear], quality[clear]
        if len(T) == 0:
            return None
        top = max(float(h[:, 2].max()) for h in scene.object_hulls_world(i)) - s.limits.table_top_z
        score = quality + s.top_down_weight * np.cos(angle_from_vertical(T)) + s.height_weight_per_m * top
        ranked = Grasps(T, width, score, np.full(len(T), i, dtype=np.int64)).sorted()
        return grasp_nms(ranked, _NEAR_DUPLICATES)[: s.candidates_per_object]

    def _collision_free(self, grasps: Grasps, hulls: HullSet, gripper: GripperModel) -> np.ndarray:
        """(N,) bool, no hull or table contact at the grasp width nor fully open."""
        table = self.settings.limits.table_top_z
        free = gripper_hull_collisions(
            grasps.T_world_grasp, grasps.width_m, hulls, table, gripper=gripper
        ).collision_free
        idx = np.flatnonzero(free)
        free[idx] = gripper_hull_collisions(
            grasps.T_world_grasp[idx],
            grasps.width_m[idx],
            hulls,
            table,
            opening_m=gripper.max_width_m,
            gripper=gripper,
        ).collision_free
        return free
