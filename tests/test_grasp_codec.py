"""HGGD 7-tuple codec: conventions on hand-made grasps, round trips over random cameras."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hggd_sim.grasp.codec import (
    GraspTuples,
    decode,
    encode,
    encode_in_depth_image,
    surface_depth_at,
    wrap_symmetric,
)
from hggd_sim.grasp.frames import flip_symmetric
from hggd_sim.transforms import make_T

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 180.0], [0.0, 0.0, 1.0]])
# At the principal point the ray is the optical axis: R0(theta = 0) = [z, x, y] of the camera.
R0_CENTRE = np.column_stack([[0, 0, 1], [1, 0, 0], [0, 1, 0]]).astype(float)


def _encode_one(R_cam, center=(0.0, 0.0, 0.5), width=0.05, surface=0.48, T_wc=None):
    T_wc = np.eye(4) if T_wc is None else T_wc
    T = T_wc @ make_T(R_cam, np.asarray(center, float))
    return encode(T[None], width, K, T_wc, surface)


def test_top_down_grasp_at_the_principal_point():
    t = _encode_one(R0_CENTRE)
    assert (t.u[0], t.v[0]) == pytest.approx((320.0, 180.0))
    assert t.theta[0] == pytest.approx(0.0, abs=1e-12)
    assert t.gamma[0] == pytest.approx(0.0, abs=1e-12) and t.beta[0] == pytest.approx(0.0, abs=1e-12)
    assert t.depth_offset_m[0] == pytest.approx(0.02)  # 0.5 m centre, surface at 0.48 m
    assert t.width_px[0] == pytest.approx(0.05 * 600 / 0.5)
    assert t.width_m[0] == pytest.approx(0.05)


def test_theta_is_the_image_angle_of_the_closing_axis():
    # Closing along the image diagonal (+u, +v): theta = 45 degrees.
    R = R0_CENTRE @ Rotation.from_euler("x", 45, degrees=True).as_matrix()
    assert _encode_one(R).theta[0] == pytest.approx(np.pi / 4)
    # Closing straight down the image (theta = 90 degrees) wraps to -90 degrees: the twin.
    R = R0_CENTRE @ Rotation.from_euler("x", 90, degrees=True).as_matrix()
    t = _encode_one(R)
    assert t.theta[0] == pytest.approx(-np.pi / 2)
    decoded = decode(t, K, np.eye(4), 0.48).T_world_grasp[0]
    np.testing.assert_allclose(decoded, flip_symmetric(make_T(R, [0, 0, 0.5])), atol=1e-12)


def test_gamma_tilts_towards_the_closing_axis_and_beta_about_it():
    R = R0_CENTRE @ Rotation.from_euler("z", 20, degrees=True).as_matrix()
    t = _encode_one(R)
    assert np.degrees(t.gamma[0]) == pytest.approx(20.0)
    assert t.beta[0] == pytest.approx(0.0, abs=1e-12) and t.theta[0] == pytest.approx(0.0, abs=1e-12)
    # The approach leans towards +u (the closing direction y0 at theta = 0).
    assert R[0, 0] > 0
    R = R0_CENTRE @ Rotation.from_euler("y", -15, degrees=True).as_matrix()
    t = _encode_one(R)
    assert np.degrees(t.beta[0]) == pytest.approx(-15.0)
    assert t.gamma[0] == pytest.approx(0.0, abs=1e-12)
    R = R0_CENTRE @ Rotation.from_euler("ZY", [25, 10], degrees=True).as_matrix()
    t = _encode_one(R)
    np.testing.assert_allclose(np.degrees([t.gamma[0], t.beta[0]]), [25, 10], atol=1e-9)


def test_off_axis_grasp_aligned_with_its_ray_has_no_tilt():
    center = np.array([0.2, -0.1, 0.8])
    ray = center / np.linalg.norm(center)
    closing = np.cross(ray, [0.0, 0.0, 1.0])
    closing /= np.linalg.norm(closing)
    t = _encode_one(np.column_stack([ray, closing, np.cross(ray, closing)]), center=center)
    assert abs(t.gamma[0]) < 1e-12 and abs(t.beta[0]) < 1e-12


def test_wrap_symmetric():
    theta, gamma, beta = wrap_symmetric(
        np.array([0.1, np.pi / 2, -np.pi / 2, 2.0 * np.pi + 0.3, np.pi + 0.2, -3.0]),
        np.ones(6),
        -np.ones(6),
    )
    np.testing.assert_allclose(theta, [0.1, -np.pi / 2, -np.pi / 2, 0.3, 0.2, np.pi - 3.0])
    np.testing.assert_allclose(gamma, [1, -1, 1, 1, -1, -1])
    np.testing.assert_allclose(beta, -gamma)


def test_surface_depth_lookup_and_depth_image_encoding():
    depth = np.zeros((360, 640))
    depth[180, 320] = 0.47
    np.testing.assert_allclose(surface_depth_at(depth, [320.2, 1000.0], [179.6, 10.0]), [0.47, 0.0])
    T = make_T(R0_CENTRE, [0.0, 0.0, 0.5])[None]
    t = encode_in_depth_image(T, 0.05, K, np.eye(4), depth)
    assert t.depth_offset_m[0] == pytest.approx(0.03)
    with pytest.raises(ValueError, match="in front of the camera"):
        encode(make_T(R0_CENTRE, [0, 0, -0.5])[None], 0.05, K, np.eye(4), 0.5)


def _random_problem(seed: int, n: int):
    """A random camera and n random grasps in its view, away from the degenerate case."""
    rng = np.random.default_rng(seed)
    f = rng.uniform(300.0, 900.0)
    K_r = np.array(
        [
            [f, 0.0, rng.uniform(250, 390)],
            [0.0, f * rng.uniform(0.95, 1.05), rng.uniform(130, 230)],
            [0, 0, 1],
        ]
    )
    T_wc = make_T(Rotation.random(random_state=rng).as_matrix(), rng.uniform(-1, 1, 3))
    u, v, z = rng.uniform(0, 640, n), rng.uniform(0, 360, n), rng.uniform(0.2, 2.0, n)
    c = z[:, None] * (np.stack([u, v, np.ones(n)], axis=1) @ np.linalg.inv(K_r).T)
    R = Rotation.random(n, random_state=rng).as_matrix()
    ray = c / np.linalg.norm(c, axis=1, keepdims=True)
    bad = np.abs(np.einsum("ij,ij->i", R[:, :, 1], ray)) > 0.98
    while bad.any():  # the closing axis must not run along the ray
        R[bad] = Rotation.random(int(bad.sum()), random_state=rng).as_matrix()
        bad = np.abs(np.einsum("ij,ij->i", R[:, :, 1], ray)) > 0.98
    T_world = T_wc @ make_T(R, c)
    surface = z - rng.uniform(-0.04, 0.04, n)
    return K_r, T_wc, T_world, rng.uniform(0.005, 0.085, n), surface


def _same_up_to_flip(A: np.ndarray, B: np.ndarray, atol: float) -> np.ndarray:
    direct = np.abs(A - B).max(axis=(1, 2))
    flipped = np.abs(A - flip_symmetric(B)).max(axis=(1, 2))
    return np.minimum(direct, flipped) <= atol


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_decode_inverts_encode_up_to_the_symmetric_flip(seed):
    K_r, T_wc, T_world, width, surface = _random_problem(seed, 16)
    t = encode(T_world, width, K_r, T_wc, surface)
    assert np.all((t.theta >= -np.pi / 2) & (t.theta < np.pi / 2))
    decoded = decode(t, K_r, T_wc, surface)
    assert _same_up_to_flip(decoded.T_world_grasp, T_world, 1e-6).all()
    np.testing.assert_allclose(decoded.width_m, width, atol=1e-9)
    np.testing.assert_allclose(t.width_px, width * K_r[0, 0] / (surface + t.depth_offset_m))
    # The symmetric form decodes to the flipped grasp, and wraps back to the same tuple.
    twin = decode(t.symmetric(), K_r, T_wc, surface).T_world_grasp
    np.testing.assert_allclose(twin, flip_symmetric(decoded.T_world_grasp), atol=1e-6)
    back = t.symmetric().wrapped()
    np.testing.assert_allclose(np.cos(back.theta - t.theta), 1.0, atol=1e-9)
    np.testing.assert_allclose(back.gamma, t.gamma, atol=1e-9)
    # Encoding the twin gives the same wrapped tuple (one label per physical grasp).
    t_twin = encode(flip_symmetric(T_world), width, K_r, T_wc, surface)
    for name in ("u", "v", "gamma", "beta", "depth_offset_m"):
        np.testing.assert_allclose(getattr(t_twin, name), getattr(t, name), atol=1e-7, err_msg=name)
    np.testing.assert_allclose(np.cos(t_twin.theta - t.theta), 1.0, atol=1e-9)


def test_decode_accepts_a_batch_built_by_hand():
    n = 3
    t = GraspTuples(
        u=np.array([100.0, 320.0, 500.0]),
        v=np.array([50.0, 180.0, 300.0]),
        theta=np.array([0.3, -1.0, 1.2]),
        width_m=np.zeros(n),
        width_px=np.array([40.0, 60.0, 80.0]),
        depth_offset_m=np.array([0.01, -0.01, 0.0]),
        gamma=np.array([0.2, 0.0, -0.4]),
        beta=np.array([-0.3, 0.1, 0.0]),
    )
    decoded = decode(t, K, np.eye(4), np.array([0.6, 0.7, 0.8]))
    again = encode(decoded.T_world_grasp, decoded.width_m, K, np.eye(4), np.array([0.6, 0.7, 0.8]))
    for name in ("u", "v", "theta", "width_px", "depth_offset_m", "gamma", "beta"):
        np.testing.assert_allclose(getattr(again, name), getattr(t, name), atol=1e-9, err_msg=name)
    np.testing.assert_allclose(decoded.width_m, t.width_px * np.array([0.61, 0.69, 0.8]) / 600.0)
