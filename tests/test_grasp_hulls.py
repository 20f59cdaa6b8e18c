"""Exact box-vs-convex-hull tests, against linear programming and hand-made edge cases."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.optimize import linprog
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from hggd_sim.errors import MeshError
from hggd_sim.grasp.hulls import ConvexHullData, HullSet, boxes_hit_hull


def _lp_intersects(R, center_w, half, hull_vertices, slack=0.0) -> bool:
    """Reference: is {x = c + R s, |s_i| <= h_i + slack} inside the hull feasible (LP)."""
    eq = ConvexHull(hull_vertices).equations
    A = eq[:, :3] @ R
    b = -eq[:, 3] - eq[:, :3] @ center_w
    bounds = [(-h - slack, h + slack) for h in half]
    return linprog(np.zeros(3), A_ub=A, b_ub=b, bounds=bounds, method="highs").status == 0


def _check_against_lp(hull_points, n_boxes, seed, spread) -> float:
    rng = np.random.default_rng(seed)
    R = Rotation.random(n_boxes, random_state=rng).as_matrix()
    center = rng.uniform(-spread, spread, (n_boxes, 3))
    half = rng.uniform(0.002, 0.02, (n_boxes, 3))
    hit = boxes_hit_hull(R, center, half, ConvexHullData.from_points(hull_points))
    checked = 0
    for i in range(n_boxes):
        inflated = _lp_intersects(R[i], center[i], half[i], hull_points, slack=1e-7)
        if inflated and not _lp_intersects(R[i], center[i], half[i], hull_points, slack=-1e-7):
            continue  # touching within 0.1 micron: either answer is right
        assert hit[i] == inflated, i
        checked += 1
    assert checked > 0.98 * n_boxes
    return float(hit.mean())


def test_small_hulls_agree_with_linear_programming():
    rng = np.random.default_rng(7)
    for seed in range(4):
        points = rng.normal(size=(12, 3)) * rng.uniform(0.01, 0.03, 3)
        assert 0.05 < _check_against_lp(points, 150, seed, 0.05) < 0.95


def test_big_hulls_agree_with_linear_programming():
    # 400 points on an ellipsoid: the inscribed 64-vertex hull settles most contacts.
    rng = np.random.default_rng(3)
    d = rng.normal(size=(400, 3))
    points = d / np.linalg.norm(d, axis=1, keepdims=True) * [0.04, 0.03, 0.02]
    data = ConvexHullData.from_points(points)
    assert data.inner is not None and len(data.inner.vertices) == 64
    assert 0.05 < _check_against_lp(points, 200, 5, 0.06) < 0.95


@pytest.mark.parametrize("delta, colliding", [(1e-4, False), (-1e-4, True)])
def test_edge_against_edge(delta, colliding):
    # Hull: a 2 cm cube turned 45 degrees about z; its vertical edge sits at x = s sqrt(2).
    # Box: the same cube turned 45 degrees about y; its edge along y faces that edge. No face
    # normal of either separates them, and neither holds a vertex of the other.
    s = 0.01
    turn_z = Rotation.from_euler("z", 45, degrees=True).as_matrix()
    hull = ConvexHullData.from_points(trimesh.creation.box([2 * s] * 3).vertices @ turn_z.T)
    R = Rotation.from_euler("y", 45, degrees=True).as_matrix()[None]
    center = np.array([[2 * np.sqrt(2) * s + delta, 0.0, 0.0]])
    assert boxes_hit_hull(R, center, np.full((1, 3), s), hull)[0] == colliding


def test_hull_set_preparation():
    rng = np.random.default_rng(0)
    clouds = [rng.normal(size=(30, 3)) * 0.02 + rng.uniform(-1, 1, 3) for _ in range(3)]
    hs = HullSet.from_vertices(clouds)
    assert len(hs) == 3
    for k, cloud in enumerate(clouds):
        assert np.all(np.linalg.norm(cloud - hs.center[k], axis=1) <= hs.radius[k] + 1e-12)
        data = hs.hulls[k]
        # Every input point satisfies every face plane; every vertex is an input point.
        assert np.all(cloud @ data.normals.T <= data.face_hi + 1e-12)
        assert np.all(np.isin(data.vertices, cloud).all(axis=1))
    with pytest.raises(MeshError, match="hull 1"):
        HullSet.from_vertices([clouds[0], np.zeros((3, 3))])
    flat = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0.01, 0.01, 0]], float)
    assert len(HullSet.from_vertices([flat])) == 1
    assert len(HullSet.from_vertices([])) == 0
