"""Offline metrics: CR, CFR, AS on hand-made cases with known answers."""

from __future__ import annotations

import numpy as np
import trimesh

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.hulls import HullSet
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.labels.offline_metrics import (
    SceneGeometry,
    coverage_rate,
    first_cover_rank,
    judge,
    offline_metrics,
)
from hggd_sim.transforms import make_T

BOX = trimesh.creation.box([0.05, 0.05, 0.08])  # on the table: centre at z = 0.04
T_BOX = make_T(np.eye(3), [0.0, 0.0, 0.04])
HULLS = HullSet.from_vertices([np.asarray(BOX.vertices) + T_BOX[:3, 3]])
GEOMETRY = SceneGeometry((BOX,), T_BOX[None], HULLS)
TOP_DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]).T  # x down, y along world x


def grasps_at(centers, R=TOP_DOWN, width=0.07):
    centers = np.atleast_2d(centers)
    T = np.array([make_T(R, c) for c in centers])
    n = len(T)
    return Grasps(T, np.full(n, width), np.linspace(1, 0.5, n))


def random_labels(rng, n=30):
    from scipy.spatial.transform import Rotation

    R = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    T = np.array([make_T(r, c) for r, c in zip(R, rng.uniform(-0.1, 0.1, (n, 3)), strict=True)])
    return Grasps(T, np.full(n, 0.05), np.ones(n))


def test_cr_of_labels_against_themselves_and_their_twins_is_one():
    labels = random_labels(np.random.default_rng(0))
    assert coverage_rate(labels, labels) == 1.0
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # rotated by pi about x: the same grasp
    twins = Grasps(labels.T_world_grasp @ flip, labels.width_m, labels.score)
    assert coverage_rate(labels, twins) == 1.0


def test_cr_of_displaced_or_rotated_predictions_is_zero():
    labels = random_labels(np.random.default_rng(1))
    moved = labels.T_world_grasp.copy()
    moved[:, :3, 3] += np.array([0.05, 0.0, 0.0])
    assert coverage_rate(labels, Grasps(moved, labels.width_m, labels.score)) == 0.0
    rz = make_T(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), [0, 0, 0])  # 90 deg
    turned = Grasps(labels.T_world_grasp @ rz, labels.width_m, labels.score)
    assert coverage_rate(labels, turned) == 0.0
    near = labels.T_world_grasp.copy()
    near[:, :3, 3] += np.array([0.0, 0.015, 0.0])  # within 2 cm, same rotation: covered
    assert coverage_rate(labels, Grasps(near, labels.width_m, labels.score)) == 1.0


def test_first_cover_rank_gives_top_k_coverage():
    labels = random_labels(np.random.default_rng(2), 10)
    preds = labels[np.arange(9, -1, -1)]  # reversed: label i is matched by prediction 9 - i
    np.testing.assert_array_equal(first_cover_rank(labels, preds), 9 - np.arange(10))
    j = judge(labels, preds, GEOMETRY, gripper=ROBOTIQ_2F85)
    assert [j.at_k(k).cr for k in (1, 5, 10)] == [0.1, 0.5, 1.0]


def test_cfr_through_the_box_is_zero_and_beside_it_one():
    through = grasps_at([0.0, 0.0, 0.06], width=0.02)  # fingers inside the box
    beside = grasps_at([0.2, 0.0, 0.06])
    assert offline_metrics(through, through, GEOMETRY, gripper=ROBOTIQ_2F85).cfr == 0.0
    assert offline_metrics(beside, beside, GEOMETRY, gripper=ROBOTIQ_2F85).cfr == 1.0


def test_as_face_to_face_is_high_and_in_empty_space_zero():
    grip = grasps_at([0.0, 0.0, 0.07])  # closing along x across the 5 cm faces, 7 cm open
    empty = grasps_at([0.2, 0.0, 0.07])
    assert offline_metrics(grip, grip, GEOMETRY, gripper=ROBOTIQ_2F85).as_ > 0.95
    assert offline_metrics(empty, empty, GEOMETRY, gripper=ROBOTIQ_2F85).as_ == 0.0
    # Closing 30 degrees off the face normals (about the finger-height axis): mu_min = tan 30.
    a = np.radians(30.0)
    rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    tilted = grasps_at([0.0, 0.0, 0.04], R=TOP_DOWN @ rz)
    assert abs(offline_metrics(grip, tilted, GEOMETRY, gripper=ROBOTIQ_2F85).as_ - (1.1 - np.tan(a))) < 1e-6
