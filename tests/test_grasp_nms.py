"""Grasp NMS and the symmetric rotation distances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hggd_sim.grasp.frames import flip_symmetric
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.nms import (
    DETECTOR_NMS,
    LABEL_NMS,
    NmsThresholds,
    grasp_nms,
    nms_indices,
    quaternion_distance,
    rotation_distance,
)
from hggd_sim.transforms import make_T, matrix_to_quat_wxyz, rotation_angle

RX_PI = np.diag([1.0, -1.0, -1.0])


def _about_x(deg: float) -> np.ndarray:
    return Rotation.from_euler("x", deg, degrees=True).as_matrix()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_rotation_distances_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    Ra = Rotation.random(16, random_state=rng).as_matrix()
    Rb = Rotation.random(16, random_state=rng).as_matrix()
    brute = np.minimum(rotation_angle(Ra, Rb), rotation_angle(Ra, Rb @ RX_PI))
    np.testing.assert_allclose(rotation_distance(Ra, Rb), brute, atol=1e-7)
    np.testing.assert_allclose(rotation_distance(Ra, Rb @ RX_PI), brute, atol=1e-7)
    qa, qb = matrix_to_quat_wxyz(Ra), matrix_to_quat_wxyz(Rb)
    np.testing.assert_allclose(quaternion_distance(qa, qb), 1 - np.cos(brute / 2), atol=1e-9)
    # Sign of a quaternion does not matter, nor which twin is given.
    np.testing.assert_allclose(quaternion_distance(qa, -qb), 1 - np.cos(brute / 2), atol=1e-9)
    qb_twin = matrix_to_quat_wxyz(Rb @ RX_PI)
    np.testing.assert_allclose(quaternion_distance(qa, qb_twin), 1 - np.cos(brute / 2), atol=1e-9)


def test_rotation_distance_values():
    I3 = np.eye(3)
    assert rotation_distance(I3, RX_PI) == pytest.approx(0.0, abs=1e-7)
    assert rotation_distance(I3, _about_x(100)) == pytest.approx(np.radians(80), abs=1e-9)
    Rz = Rotation.from_euler("z", 40, degrees=True).as_matrix()
    assert rotation_distance(I3, Rz) == pytest.approx(np.radians(40), abs=1e-9)
    assert quaternion_distance([1, 0, 0, 0], [0, 1, 0, 0]) == pytest.approx(0.0, abs=1e-12)


def _grasps(rotations, centers, scores) -> Grasps:
    T = make_T(np.asarray(rotations), np.asarray(centers, float))
    return Grasps(T, np.full(len(scores), 0.05), np.asarray(scores, float))


#: The HGGD authors' label thresholds (this project's labels use LABEL_NMS, 1 cm / 30 degrees).
TWO_CM_60 = NmsThresholds(0.02, float(np.radians(60.0)))


def test_symmetric_duplicates_are_suppressed_distant_ones_kept():
    I3 = np.eye(3)
    T0 = make_T(I3, [0.0, 0.0, 0.0])
    rotations = [
        I3,  # 0 best
        flip_symmetric(T0)[:3, :3],  # 1 the symmetric twin, 5 mm away: a duplicate
        _about_x(90),  # 2 same place, rotated 90 degrees about the approach: kept
        I3,  # 3 5 cm away: kept
        _about_x(50),  # 4 1.9 cm away, 50 degrees: suppressed by 2 cm / 60 degrees
        _about_x(185),  # 5 1 cm away, 5 degrees from the twin: suppressed
        I3,  # 6 2.1 cm away: kept
    ]
    centers = [
        [0, 0, 0],
        [0.005, 0, 0],
        [0, 0, 0],
        [0.05, 0, 0],
        [0, 0.019, 0],
        [0, 0, 0.01],
        [0, -0.021, 0],
    ]
    scores = [1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4]
    g = _grasps(rotations, centers, scores)
    np.testing.assert_array_equal(nms_indices(g.T_world_grasp, g.score, TWO_CM_60), [0, 2, 3, 6])
    # HGGD's detector thresholds: 3 cm / 30 degrees; 50 degrees apart is no duplicate there.
    np.testing.assert_array_equal(nms_indices(g.T_world_grasp, g.score, DETECTOR_NMS), [0, 2, 3, 4])
    # Order comes from the scores, not the input order.
    shuffled = g[np.array([6, 5, 4, 3, 2, 1, 0])]
    kept = grasp_nms(shuffled, TWO_CM_60)
    np.testing.assert_allclose(kept.score, [1.0, 0.8, 0.7, 0.4])
    # The labels' 1 cm / 30 degrees keeps 4 (50 degrees) and 5 (1 cm is not < 1 cm) too.
    np.testing.assert_array_equal(nms_indices(g.T_world_grasp, g.score, LABEL_NMS), [0, 2, 3, 4, 5, 6])


def test_greedy_suppression_does_not_chain():
    # B is within 2 cm of A, C within 2 cm of B but 3 cm from A: A and C survive.
    g = _grasps([np.eye(3)] * 3, [[0, 0, 0], [0.015, 0, 0], [0.03, 0, 0]], [0.9, 0.8, 0.7])
    np.testing.assert_array_equal(nms_indices(g.T_world_grasp, g.score, TWO_CM_60), [0, 2])
    assert len(grasp_nms(Grasps.empty())) == 0
