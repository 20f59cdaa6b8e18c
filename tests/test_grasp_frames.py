"""The grasp frame <-> 2F-85 pinch-site transform and the symmetric flip."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hggd_sim.grasp.frames import (
    T_PINCH_GRASP,
    flip_symmetric,
    grasp_pose_from_pinch,
    pinch_pose_from_grasp,
)
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.transforms import make_T


def _random_poses(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=rng).as_matrix()
    return make_T(R, rng.uniform(-1, 1, (n, 3)))


def test_axes_map_as_documented():
    R = T_PINCH_GRASP[:3, :3]
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 0, 1])  # approach = pinch +z
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 1, 0])  # closing = pinch y
    np.testing.assert_allclose(R @ [0, 0, 1], [-1, 0, 0])  # height = -pinch x
    assert np.linalg.det(R) == 1.0
    np.testing.assert_allclose(T_PINCH_GRASP[:3, 3], 0.0)
    # The grasp origin is 0.145 m along the 2F-85 base's +z.
    np.testing.assert_allclose(ROBOTIQ_2F85.T_base_grasp()[:3, 3], [0, 0, 0.145])
    np.testing.assert_allclose(
        ROBOTIQ_2F85.T_grasp_base() @ ROBOTIQ_2F85.T_base_grasp(), np.eye(4), atol=1e-15
    )


def test_pinch_pose_places_pinch_z_along_the_approach():
    T_world_grasp = _random_poses(3, 10)
    T_world_pinch = pinch_pose_from_grasp(T_world_grasp)
    np.testing.assert_allclose(T_world_pinch[:, :3, 2], T_world_grasp[:, :3, 0], atol=1e-12)
    np.testing.assert_allclose(T_world_pinch[:, :3, 1], T_world_grasp[:, :3, 1], atol=1e-12)
    np.testing.assert_allclose(T_world_pinch[:, :3, 0], -T_world_grasp[:, :3, 2], atol=1e-12)
    np.testing.assert_allclose(T_world_pinch[:, :3, 3], T_world_grasp[:, :3, 3], atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_round_trips_and_flip_involution(seed):
    T = _random_poses(seed, 8)
    np.testing.assert_allclose(grasp_pose_from_pinch(pinch_pose_from_grasp(T)), T, atol=1e-12)
    np.testing.assert_allclose(pinch_pose_from_grasp(grasp_pose_from_pinch(T)), T, atol=1e-12)
    single = T[0]
    np.testing.assert_allclose(grasp_pose_from_pinch(pinch_pose_from_grasp(single)), single)
    flipped = flip_symmetric(T)
    np.testing.assert_allclose(flip_symmetric(flipped), T, atol=1e-12)
    np.testing.assert_allclose(flipped[:, :3, 3], T[:, :3, 3], atol=1e-12)  # centre kept
    np.testing.assert_allclose(flipped[:, :3, 0], T[:, :3, 0], atol=1e-12)  # approach kept
    np.testing.assert_allclose(flipped[:, :3, 1], -T[:, :3, 1], atol=1e-12)  # closing reversed
    assert not np.allclose(flipped, T)
