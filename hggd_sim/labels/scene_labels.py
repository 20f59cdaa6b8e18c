"""Scene-level grasp labels: object grasps placed at the settled poses, collision-free, NMS'd.

For every active object of a scene, its object-frame grasps
(:func:`hggd_sim.labels.object_grasps.object_grasps`) are moved by the true object pose
and checked exactly against the 2F-85 geometry (:func:`gripper_hull_collisions`): every
active object's world hulls plus the table half-space, at the grasp width and fully open
(``MAX_WIDTH_M``), as the executor approaches. The collision-free ones are reduced by grasp
NMS (:data:`LABEL_NMS`, 1 cm / 30 degrees, gripper symmetry included) so each scene keeps a
compact set, ranked by the force-closure quality, each carrying the index of its object.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.gripper_collision import gripper_hull_collisions
from hggd_sim.grasp.hulls import HullSet
from hggd_sim.grasp.mesh_antipodal import AntipodalConfig
from hggd_sim.grasp.nms import LABEL_NMS, NmsThresholds, grasp_nms
from hggd_sim.labels.object_grasps import object_grasps
from hggd_sim.scene import names

if TYPE_CHECKING:
    from pathlib import Path

    from hggd_sim.scene.scene import Scene


@dataclass(frozen=True)
class SceneLabelConfig:
    """How scene labels are made.

    Attributes:
        sampling: the per-object antipodal sampler (part of the object-grasp cache key).
        sample_seed: seed of the per-object sampling.
        nms: duplicate thresholds (:data:`LABEL_NMS`, 1 cm / 30 degrees).
        max_labels: keep at most this many after NMS, best first (0: no limit).
        table_top_z: height of the table top, metres.
    """

    sampling: AntipodalConfig = field(default_factory=AntipodalConfig)
    sample_seed: int = 0
    nms: NmsThresholds = LABEL_NMS
    max_labels: int = 0
    table_top_z: float = names.TABLE_TOP_Z


def scene_hulls(scene: Scene) -> HullSet:
    """Every active object's convex hulls in the world frame, prepared."""
    return HullSet.from_vertices([h for i in scene.active_indices() for h in scene.object_hulls_world(i)])


def collision_free_mask(
    grasps: Grasps, hulls: HullSet, table_top_z: float = names.TABLE_TOP_Z, *, gripper: GripperModel
) -> np.ndarray:
    """(N,) bool: no contact of ``gripper`` with a hull or the table at the grasp width nor
    fully open (the approach)."""
    T, width = grasps.T_world_grasp, grasps.width_m
    free = gripper_hull_collisions(T, width, hulls, table_top_z, gripper=gripper).collision_free
    idx = np.flatnonzero(free)
    free[idx] = gripper_hull_collisions(
        T[idx], width[idx], hulls, table_top_z, opening_m=gripper.max_width_m, gripper=gripper
    ).collision_free
    return free


def placed_object_grasps(
    scene: Scene, config: SceneLabelConfig, cache_dir: Path | None = None, *, gripper: GripperModel
) -> Grasps:
    """All object grasps for ``gripper`` of the active objects at their current poses, with
    object_id."""
    batches = []
    for i in scene.active_indices():
        local = object_grasps(
            scene.objects[i], config.sampling, config.sample_seed, cache_dir, gripper=gripper
        )
        if len(local) == 0:
            continue
        T = scene.object_pose(i) @ local.T_world_grasp
        batches.append(Grasps(T, local.width_m, local.score, np.full(len(local), i, dtype=np.int64)))
    return Grasps.concatenate(batches)


def scene_labels(
    scene: Scene,
    config: SceneLabelConfig = SceneLabelConfig(),
    cache_dir: Path | None = None,
    *,
    gripper: GripperModel,
) -> Grasps:
    """The collision-free, NMS-reduced grasp labels of a (settled) scene.

    Args:
        scene: the scene at its current state (poses, ``active``).
        config: sampling, NMS and table settings.
        cache_dir: object-grasp cache folder (default under ``cache_root()``).
        gripper: the gripper the labels are for.

    Returns:
        Grasps in the world frame, best first, with ``object_id`` (scene object index) and
        ``score`` the force-closure quality in [0, 1].
    """
    placed = placed_object_grasps(scene, config, cache_dir, gripper=gripper).sorted()
    if len(placed) == 0:
        return Grasps.empty()
    # Grasps reaching below the table are dropped first: it is the cheap half of the test.
    above = ~gripper_hull_collisions(
        placed.T_world_grasp,
        placed.width_m,
        HullSet((), np.zeros((0, 3)), np.zeros(0)),
        config.table_top_z,
        gripper=gripper,
    ).hits_table
    placed = placed[above]
    labels = placed[collision_free_mask(placed, scene_hulls(scene), config.table_top_z, gripper=gripper)]
    labels = grasp_nms(labels, config.nms)
    return labels[: config.max_labels] if config.max_labels > 0 else labels
