"""Cloud points inside the exact 2F-85 boxes."""

from __future__ import annotations

import numpy as np

from hggd_sim.detectors.gripper_cloud import FINGER_BOXES, gripper_box_point_counts, occluded_finger_points
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.transforms import make_T

TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def test_points_in_each_box_count_and_points_between_the_jaws_do_not():
    T = make_T(TOP_DOWN, [0.1, -0.2, 0.3])
    boxes = ROBOTIQ_2F85.boxes(0.085)
    centers_world = boxes.center @ TOP_DOWN.T + T[:3, 3]
    between = T[:3, 3] + np.array([0.0, 0.02, -0.01])  # grasp frame (0.01, 0.02, 0): inside the jaws
    counts = gripper_box_point_counts(
        T[None], 0.085, np.vstack([centers_world, between]), gripper=ROBOTIQ_2F85
    )
    assert counts[0] == len(ROBOTIQ_2F85.box_names)
    assert gripper_box_point_counts(T[None], 0.085, between[None], gripper=ROBOTIQ_2F85)[0] == 0


def test_the_open_fingers_reach_further_out_than_the_pads():
    T = make_T(TOP_DOWN, [0.0, 0.0, 0.0])[None]
    # 60 mm out along the closing axis, 45 mm behind the pinch point: in the open gripper's
    # follower link near its top, well outside the pad (ends 50.5 mm out).
    point = np.array([[0.0, 0.060, 0.045]])
    assert gripper_box_point_counts(T, 0.085, point, gripper=ROBOTIQ_2F85)[0] == 1
    assert (
        gripper_box_point_counts(T, 0.02, point, gripper=ROBOTIQ_2F85)[0] == 0
    )  # closed, the links are inside
    # 65 mm out beside the fingertips (10 mm behind the pinch point): the follower is at most
    # 57 mm out there; a single box around the whole link counted this point.
    assert gripper_box_point_counts(T, 0.085, np.array([[0.0, 0.065, 0.010]]), gripper=ROBOTIQ_2F85)[0] == 0


def test_matches_a_brute_force_count():
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.2, 0.2, (3000, 3))
    R = np.linalg.qr(rng.normal(size=(5, 3, 3)))[0]
    R[np.linalg.det(R) < 0, :, 0] *= -1
    T = make_T(R, rng.uniform(-0.05, 0.05, (5, 3)))
    widths = np.array([0.0, 0.02, 0.05, 0.07, 0.085])
    counts = gripper_box_point_counts(T, widths, points, grasps_per_batch=2, gripper=ROBOTIQ_2F85)
    for i in range(5):
        q = (points - T[i, :3, 3]) @ T[i, :3, :3]
        b = ROBOTIQ_2F85.boxes(widths[i])
        inside = np.all((q[:, None] >= b.lower) & (q[:, None] <= b.upper), axis=2).any(axis=1)
        assert counts[i] == inside.sum()
    assert counts.sum() > 0
    # Only the fingers, each grown by 5 mm on every side.
    fingers = [ROBOTIQ_2F85.box_names.index(name) for name in FINGER_BOXES]
    grown = gripper_box_point_counts(
        T, widths, points, names=FINGER_BOXES, inflate_m=0.005, gripper=ROBOTIQ_2F85
    )
    for i in range(5):
        q = (points - T[i, :3, 3]) @ T[i, :3, :3]
        b = ROBOTIQ_2F85.boxes(widths[i])
        lo, hi = b.lower[fingers] - 0.005, b.upper[fingers] + 0.005
        assert grown[i] == np.all((q[:, None] >= lo) & (q[:, None] <= hi), axis=2).any(axis=1).sum()
    assert grown.sum() > 0


# A camera 1 m above the table looking straight down (camera y = world -y).
K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 180.0], [0.0, 0.0, 1.0]])
T_WC = make_T(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 1.0])
# Top-down grasps closing along world x (grasp z = world -y).
DOWN = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


def _depth(top_z: float, half_width_m: float | None = None) -> np.ndarray:
    """A box top at ``top_z`` (over |x| <= half_width_m, or everywhere), the table elsewhere."""
    depth = np.full((360, 640), 1.0, dtype=np.float32)
    u = np.arange(640)
    if half_width_m is None:
        depth[:] = 1.0 - top_z
    else:
        x = (u - 320.0) / 500.0 * (1.0 - top_z)  # world x of each column at the box top
        depth[:, np.abs(x) <= half_width_m] = 1.0 - top_z
    return depth


def test_fingers_just_behind_the_seen_surface_are_in_the_object():
    def hidden(centre_z, depth, width=0.04):
        T = make_T(DOWN, [0.0, 0.0, centre_z])[None]
        return occluded_finger_points(T, width, depth, K, T_WC, band_m=0.025, gripper=ROBOTIQ_2F85)[0]

    top = _depth(0.3)
    assert hidden(0.29, top) > 0  # the pads reach 1-2.4 cm under the top: inside the box
    assert hidden(0.33, top) == 0  # above the top: seen free space
    assert hidden(0.20, top) == 0  # 4.5 cm and more under the top: past the band
    assert hidden(-0.01, _depth(0.0)) == 0  # under the table: the table check's business
    # Fingers around a 40 mm block: inside it when closed, beside it when open wide.
    block = _depth(0.3, half_width_m=0.02)
    assert hidden(0.29, block, width=0.02) > 0 and hidden(0.29, block, width=0.085) == 0
