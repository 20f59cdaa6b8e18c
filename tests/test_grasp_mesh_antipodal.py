"""Antipodal sampling and force-closure scoring on meshes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hggd_sim.grasp.gripper_collision import gripper_hull_collisions
from hggd_sim.grasp.mesh_antipodal import (
    AntipodalConfig,
    antipodal_scores,
    mu_min_from_normals,
    sample_antipodal_grasps,
    score_from_mu,
)
from hggd_sim.grasp.raycast import SegmentCaster
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.transforms import make_T

EXTENTS = np.array([0.05, 0.07, 0.12])  # the 12 cm side is wider than the gripper opens


@pytest.fixture(scope="module")
def box() -> trimesh.Trimesh:
    return trimesh.creation.box(EXTENTS)


def _grasp(center, closing, approach) -> np.ndarray:
    y = np.asarray(closing, float) / np.linalg.norm(closing)
    x = np.asarray(approach, float) - np.dot(approach, y) * y
    x /= np.linalg.norm(x)
    return make_T(np.column_stack([x, y, np.cross(x, y)]), np.asarray(center, float))


def test_quality_definition():
    y = np.array([[0.0, 1.0, 0.0]] * 4)
    n_pos = np.array([[0, 1, 0], [0, 1, 0], [np.sin(0.3), np.cos(0.3), 0], [1, 0, 0]], float)
    n_neg = np.array([[0, -1, 0], [0, -np.cos(0.5), np.sin(0.5)], [0, -1, 0], [0, -1, 0]], float)
    mu = mu_min_from_normals(y, n_pos, n_neg)
    np.testing.assert_allclose(mu[:3], [0.0, np.tan(0.5), np.tan(0.3)], atol=1e-12)
    assert np.isinf(mu[3])  # a contact normal perpendicular to the closing line
    np.testing.assert_allclose(score_from_mu([0.0, 0.1, 0.6, 1.1, 5.0, np.inf]), [1, 1, 0.5, 0, 0, 0])


def test_face_to_face_grasp_scores_one(box):
    T = _grasp([0, 0, 0.01], closing=[1, 0, 0], approach=[0, 0, -1])[None]
    res = antipodal_scores(box, T, 0.06)
    assert res.held[0]
    assert res.mu_min[0] == pytest.approx(0.0, abs=1e-9)
    assert res.score[0] == pytest.approx(1.0)
    np.testing.assert_allclose(res.contacts[0], [[0.025, 0, 0.01], [-0.025, 0, 0.01]], atol=1e-9)


def test_grasp_squeezing_an_edge_scores_low(box):
    # Closing line at 45 degrees across the vertical edge at (+2.5, +3.5) cm: one pad meets
    # the +x face, the other the +y face.
    T = _grasp([0.02, 0.03, 0.0], closing=[1, -1, 0], approach=[-1, -1, 0])[None]
    res = antipodal_scores(box, T, 0.03)
    assert res.held[0]
    assert res.mu_min[0] == pytest.approx(1.0, abs=1e-9)  # tan 45 degrees
    assert res.score[0] == pytest.approx(0.1, abs=1e-9)
    # A tilted line across the two x faces: mu_min = tan(30 degrees).
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    res = antipodal_scores(box, _grasp([0, 0, 0], [c, s, 0], [0, 0, -1])[None], 0.08)
    assert res.mu_min[0] == pytest.approx(np.tan(np.radians(30)), abs=1e-9)


def test_grasps_that_hold_nothing_score_zero(box):
    far = _grasp([0.3, 0, 0], closing=[1, 0, 0], approach=[0, 0, -1])
    too_narrow = _grasp([0, 0, 0], closing=[1, 0, 0], approach=[0, 0, -1])  # pads inside
    beside = _grasp([0, 0.05, 0], closing=[1, 0, 0], approach=[0, 0, -1])  # line misses
    res = antipodal_scores(box, np.stack([far, too_narrow, beside]), np.array([0.06, 0.03, 0.06]))
    assert not res.held.any()
    np.testing.assert_array_equal(res.score, 0.0)
    assert np.isinf(res.mu_min).all() and np.isnan(res.contacts).all()


def test_sampling_on_a_box_closes_along_face_normals(box):
    res = sample_antipodal_grasps(box, [box.vertices], np.random.default_rng(3), gripper=ROBOTIQ_2F85)
    assert len(res) > 50
    closing = res.grasps.closing
    # Each closing axis is parallel to the x or y face normal (z is 12 cm: too wide).
    alignment = np.abs(closing)
    assert np.all(alignment[:, :2].max(axis=1) > 1 - 1e-9)
    assert np.all(alignment[:, 2] < 1e-6)
    np.testing.assert_allclose(res.mu_min, 0.0, atol=1e-9)
    np.testing.assert_allclose(res.grasps.score, 1.0)
    along_x = alignment[:, 0] > 0.5
    np.testing.assert_allclose(res.grasps.width_m[along_x], 0.05 + 0.01, atol=1e-9)
    np.testing.assert_allclose(res.grasps.width_m[~along_x], 0.07 + 0.01, atol=1e-9)
    assert along_x.any() and (~along_x).any()
    # Centres at the contact midpoints; frames orthonormal and right-handed.
    np.testing.assert_allclose(res.grasps.centers, res.contacts.mean(axis=1), atol=1e-12)
    R = res.grasps.T_world_grasp[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    # None collides with the box, at its width or fully open; each one re-scores as sampled.
    hull = [box.vertices]
    T, w = res.grasps.T_world_grasp, res.grasps.width_m
    assert gripper_hull_collisions(T, w, hull, gripper=ROBOTIQ_2F85).collision_free.all()
    assert gripper_hull_collisions(T, w, hull, opening_m=0.085, gripper=ROBOTIQ_2F85).collision_free.all()
    scored = antipodal_scores(SegmentCaster(box), T, w)
    assert scored.held.all()
    np.testing.assert_allclose(scored.score, res.grasps.score, atol=1e-9)


def test_sampling_is_reproducible(box):
    config = AntipodalConfig(n_surface_points=200, n_approach=6)
    a = sample_antipodal_grasps(box, [box.vertices], np.random.default_rng(11), config, gripper=ROBOTIQ_2F85)
    b = sample_antipodal_grasps(box, [box.vertices], np.random.default_rng(11), config, gripper=ROBOTIQ_2F85)
    c = sample_antipodal_grasps(box, [box.vertices], np.random.default_rng(12), config, gripper=ROBOTIQ_2F85)
    np.testing.assert_array_equal(a.grasps.T_world_grasp, b.grasps.T_world_grasp)
    np.testing.assert_array_equal(a.grasps.width_m, b.grasps.width_m)
    assert len(a) != len(c) or not np.array_equal(a.grasps.T_world_grasp, c.grasps.T_world_grasp)


def test_friction_limit_rejects_steep_contacts():
    # A wedge (triangular prism): its two slanted faces meet at 40 degrees, so a line
    # between them is at least 20 degrees off each normal: mu_min >= tan 20 = 0.36.
    half_angle = np.radians(20)
    length, height = 0.06, 0.05
    top = height * np.tan(half_angle)
    profile = [[0, 0], [-top, height], [top, height]]
    wedge = _prism(profile, length)
    assert wedge.is_watertight and wedge.volume > 0
    loose = sample_antipodal_grasps(
        wedge,
        [wedge.vertices],
        np.random.default_rng(0),
        AntipodalConfig(friction_mu=1.0),
        gripper=ROBOTIQ_2F85,
    )
    across = np.abs(loose.grasps.closing[:, 2]) < 0.5  # not between the end caps
    assert across.sum() > 10
    assert loose.mu_min[across].min() >= np.tan(half_angle) - 1e-6
    assert loose.mu_min.max() <= 1.0
    strict = sample_antipodal_grasps(
        wedge,
        [wedge.vertices],
        np.random.default_rng(0),
        AntipodalConfig(friction_mu=0.3),
        gripper=ROBOTIQ_2F85,
    )
    # Only the flat end caps (6 cm apart, parallel) remain antipodal at mu 0.3.
    assert len(strict) and np.all(np.abs(strict.grasps.closing[:, 2]) > 1 - 1e-9)


def _prism(profile, length) -> trimesh.Trimesh:
    """A closed prism along z from a counter-clockwise 2D triangle."""
    p = np.asarray(profile, float)
    verts = np.vstack([np.c_[p, np.full(3, -length / 2)], np.c_[p, np.full(3, length / 2)]])
    faces = [[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]]
    mesh = trimesh.Trimesh(verts, faces, process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh
