"""Per-view labels: visibility rules, and the labels.npz round trip back to 6-DoF grasps."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.nms import rotation_distance
from hggd_sim.labels.view_labels import read_view_labels, view_labels, visible_mask, write_view_labels
from hggd_sim.render.camera import intrinsics, look_at
from hggd_sim.transforms import make_T

K = intrinsics(64, 48, 50.0)
T_WC = look_at(np.array([0.0, 0.0, 0.6]), np.array([0.0, 0.0, 0.0]))  # straight down
PLANE_DEPTH = 0.6  # a flat surface at the table top, seen everywhere
DEPTH = np.full((48, 64), PLANE_DEPTH, dtype=np.float32)


def grasp(center, approach, closing_hint=(1.0, 0.0, 0.0), width=0.05):
    x = np.asarray(approach, float) / np.linalg.norm(approach)
    y = np.asarray(closing_hint, float)
    y = y - (y @ x) * x
    y /= np.linalg.norm(y)
    return make_T(np.stack([x, y, np.cross(x, y)], axis=1), center), width


def batch(items):
    T = np.array([t for t, _ in items])
    w = np.array([w for _, w in items])
    return Grasps(T, w, np.linspace(1.0, 0.5, len(items)), np.arange(len(items), dtype=np.int64))


def test_visibility_rules():
    g = batch(
        [
            grasp([0.0, 0.0, -0.02], [0.0, 0.0, -1.0]),  # top-down, 2 cm inside: kept
            grasp([0.0, 0.0, -0.02], [0.0, 0.0, 1.0]),  # approach towards the camera
            grasp([0.0, 0.0, -0.10], [0.0, 0.0, -1.0]),  # 10 cm behind the surface: occluded
            grasp([0.0, 0.0, 0.05], [0.0, 0.0, -1.0]),  # 5 cm in front of the surface
            grasp([2.0, 0.0, -0.02], [0.0, 0.0, -1.0]),  # outside the image
            grasp([0.01, 0.0, -0.035], [1.0, 0.0, -1.0]),  # oblique, away, 3.5 cm inside: kept
        ]
    )
    np.testing.assert_array_equal(visible_mask(g, K, T_WC, DEPTH), [1, 0, 0, 0, 0, 1])
    holes = DEPTH.copy()
    holes[:] = 0.0
    assert not visible_mask(g, K, T_WC, holes).any()  # invalid depth never shows a label


unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    xy=st.tuples(st.floats(-0.15, 0.15), st.floats(-0.1, 0.1)),
    inside=st.floats(0.0, 0.039),
    quat=st.tuples(unit, unit, unit, unit).filter(lambda q: np.linalg.norm(q) > 0.1),
    width=st.floats(0.01, 0.085),
)
def test_labels_npz_round_trip(xy, inside, quat, width):
    """Encode -> write -> read -> decode gives back the same grasp (up to the gripper twin)."""
    R = Rotation.from_quat(quat).as_matrix()
    centre = np.array([xy[0], xy[1], -inside])
    ray = centre - T_WC[:3, 3]
    ray /= np.linalg.norm(ray)
    if R[:, 0] @ ray <= 0.05:  # the approach must point away from the camera, along its ray
        R = R @ np.diag([-1.0, 1.0, -1.0])
    if R[:, 0] @ ray <= 0.05:
        return
    T = make_T(R, centre)
    g = Grasps(T[None], np.array([width]), np.array([0.8]), np.array([3]))
    found = view_labels(g, K, T_WC, DEPTH)
    assert len(found) == 1
    with tempfile.TemporaryDirectory() as tmp:
        path = write_view_labels(Path(tmp) / "labels.npz", found)
        back = read_view_labels(path).decode(K, T_WC, DEPTH)
    np.testing.assert_allclose(back.centers[0], T[:3, 3], atol=1e-5)
    assert rotation_distance(back.T_world_grasp[0, :3, :3], R) < 1e-4
    np.testing.assert_allclose(back.width_m, [width], rtol=1e-5)
    np.testing.assert_allclose(back.score, [0.8], rtol=1e-6)
    assert back.object_id[0] == 3


def test_round_trip_keeps_order_and_count():
    items = [grasp([0.02 * i - 0.05, 0.01, -0.01], [0.1 * i, 0.0, -1.0], (0.0, 1.0, 0.0)) for i in range(6)]
    g = batch(items)
    found = view_labels(g, K, T_WC, DEPTH)
    assert len(found) == 6
    back = found.decode(K, T_WC, DEPTH)
    np.testing.assert_allclose(back.centers, g.centers, atol=1e-6)
    np.testing.assert_array_equal(back.object_id, g.object_id)
