"""Cloud points inside the exact 2F-85 boxes."""

from __future__ import annotations

import numpy as np

from hggd_sim.detectors.gripper_cloud import gripper_box_point_counts
from hggd_sim.grasp.gripper import BOX_NAMES, gripper_boxes
from hggd_sim.transforms import make_T

TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def test_points_in_each_box_count_and_points_between_the_jaws_do_not():
    T = make_T(TOP_DOWN, [0.1, -0.2, 0.3])
    boxes = gripper_boxes(0.085)
    centers_world = boxes.center @ TOP_DOWN.T + T[:3, 3]
    between = T[:3, 3] + np.array([0.0, 0.02, -0.01])  # grasp frame (0.01, 0.02, 0): inside the jaws
    counts = gripper_box_point_counts(T[None], 0.085, np.vstack([centers_world, between]))
    assert counts[0] == len(BOX_NAMES)
    assert gripper_box_point_counts(T[None], 0.085, between[None])[0] == 0


def test_the_open_fingers_reach_further_out_than_the_pads():
    T = make_T(TOP_DOWN, [0.0, 0.0, 0.0])[None]
    # 60 mm out along the closing axis, 30 mm behind the pinch point: beside the open
    # gripper's follower link, well outside the pad (ends 50.5 mm out).
    point = np.array([[0.0, 0.060, 0.03]])
    assert gripper_box_point_counts(T, 0.085, point)[0] == 1
    assert gripper_box_point_counts(T, 0.02, point)[0] == 0  # closed, the links are inside


def test_matches_a_brute_force_count():
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.2, 0.2, (3000, 3))
    R = np.linalg.qr(rng.normal(size=(5, 3, 3)))[0]
    R[np.linalg.det(R) < 0, :, 0] *= -1
    T = make_T(R, rng.uniform(-0.05, 0.05, (5, 3)))
    widths = np.array([0.0, 0.02, 0.05, 0.07, 0.085])
    counts = gripper_box_point_counts(T, widths, points, grasps_per_batch=2)
    for i in range(5):
        q = (points - T[i, :3, 3]) @ T[i, :3, :3]
        b = gripper_boxes(widths[i])
        inside = np.all((q[:, None] >= b.lower) & (q[:, None] <= b.upper), axis=2).any(axis=1)
        assert counts[i] == inside.sum()
    assert counts.sum() > 0
