"""Scene labels: collision-free against every object and the table, NMS'd, with object ids."""

from __future__ import annotations

import numpy as np

from hggd_sim.grasp.gripper_collision import gripper_hull_collisions
from hggd_sim.grasp.mesh_antipodal import AntipodalConfig
from hggd_sim.grasp.nms import LABEL_NMS, rotation_distance
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.labels.scene_labels import SceneLabelConfig, placed_object_grasps, scene_hulls, scene_labels
from hggd_sim.transforms import make_T

CONFIG = SceneLabelConfig(sampling=AntipodalConfig(n_surface_points=150, n_approach=6))


class TwoBoxScene:
    """The part of Scene the labeller reads: two boxes on the table, 7 cm apart."""

    def __init__(self, box_a, box_b):
        self.objects = [box_a, box_b]
        self.poses = [make_T(np.eye(3), [0.0, 0.0, 0.04]), make_T(np.eye(3), [0.07, 0.0, 0.04])]

    def active_indices(self):
        return [0, 1]

    def object_pose(self, i):
        return self.poses[i]

    def object_hulls_world(self, i):
        T = self.poses[i]
        return [h @ T[:3, :3].T + T[:3, 3] for h in self.objects[i].hulls]


def test_labels_are_free_compact_and_tagged(make_box, tmp_path):
    scene = TwoBoxScene(make_box([0.05, 0.05, 0.08], "a"), make_box([0.05, 0.05, 0.08], "b"))
    placed = placed_object_grasps(scene, CONFIG, tmp_path, gripper=ROBOTIQ_2F85)
    labels = scene_labels(scene, CONFIG, tmp_path, gripper=ROBOTIQ_2F85)
    assert 0 < len(labels) < len(placed)
    assert set(np.unique(labels.object_id)) == {0, 1}
    hulls = scene_hulls(scene)
    check = gripper_hull_collisions(labels.T_world_grasp, labels.width_m, hulls, 0.0, gripper=ROBOTIQ_2F85)
    assert check.collision_free.all()
    open_check = gripper_hull_collisions(
        labels.T_world_grasp, labels.width_m, hulls, 0.0, 0.085, gripper=ROBOTIQ_2F85
    )
    assert open_check.collision_free.all()
    # Some placed grasps do collide (the table, the neighbour): the filter removed them.
    placed_free = gripper_hull_collisions(
        placed.T_world_grasp, placed.width_m, hulls, 0.0, gripper=ROBOTIQ_2F85
    ).collision_free
    assert not placed_free.all()
    assert np.all(np.diff(labels.score) <= 1e-9)
    c, R = labels.centers, labels.T_world_grasp[:, :3, :3]
    d = np.linalg.norm(c[:, None] - c[None], axis=-1)
    rot = rotation_distance(R[:, None], R[None])
    dup = (d < LABEL_NMS.translation_m) & (rot < LABEL_NMS.rotation_rad)
    np.fill_diagonal(dup, False)
    assert not dup.any()


def test_neighbour_blocks_grasps_of_an_isolated_box(make_box, tmp_path):
    """Moving box b next to a removes some of a's labels that were free when b was far."""
    a, b = make_box([0.05, 0.05, 0.08], "a"), make_box([0.05, 0.05, 0.08], "b")
    near = TwoBoxScene(a, b)
    far = TwoBoxScene(a, b)
    far.poses = [far.poses[0], make_T(np.eye(3), [0.5, 0.0, 0.04])]
    n_near = np.count_nonzero(scene_labels(near, CONFIG, tmp_path, gripper=ROBOTIQ_2F85).object_id == 0)
    n_far = np.count_nonzero(scene_labels(far, CONFIG, tmp_path, gripper=ROBOTIQ_2F85).object_id == 0)
    assert n_near < n_far
