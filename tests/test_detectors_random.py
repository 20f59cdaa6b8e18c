"""The random floor: uniform downward frames at observed points, seeded only by its rng."""

from __future__ import annotations

import numpy as np

from hggd_sim.detectors.random import RandomDetector, RandomSettings, random_downward_frames
from hggd_sim.render.observation import Observation

K = np.array([[100.0, 0.0, 31.5], [0.0, 100.0, 23.5], [0.0, 0.0, 1.0]])


def _obs() -> Observation:
    """Straight down from 0.5 m at a table with a 4 cm block (see test_detectors_cloud)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 0.5
    depth = np.full((48, 64), 0.5, dtype=np.float32)
    depth[14:34, 22:42] = 0.46
    return Observation(np.zeros((48, 64, 3), np.uint8), depth, K, T)


def test_frames_point_down_and_are_rotations():
    R = random_downward_frames(4000, np.random.default_rng(0))
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    approach = R[:, :, 0]
    assert np.all(approach[:, 2] <= 0.0)
    # Uniform on the lower half sphere: -z is uniform on [0, 1], x and y average 0.
    assert abs(np.mean(-approach[:, 2]) - 0.5) < 0.02
    assert np.all(np.abs(approach[:, :2].mean(axis=0)) < 0.03)
    # The closing direction is uniform about the approach: its world z averages 0.
    assert abs(R[:, 2, 1].mean()) < 0.03


def test_grasps_sit_on_observed_points_with_widths_in_range():
    settings = RandomSettings(n_grasps=200)
    g = RandomDetector(settings).detect(_obs(), np.random.default_rng(3))
    assert len(g) == 200
    assert np.all((g.width_m >= 0.03) & (g.width_m <= 0.085))
    # The block top (z = 4 cm) is the only observed surface; centres lie up to 2 cm past it.
    depth_past = (0.04 - g.centers[:, 2]) / -g.approach[:, 2]
    assert np.all((depth_past >= -1e-9) & (depth_past <= settings.max_depth_m + 1e-9))
    assert np.all(np.diff(g.score) <= 0)


def test_seeded_only_by_the_rng():
    a = RandomDetector().detect(_obs(), np.random.default_rng(5))
    b = RandomDetector().detect(_obs(), np.random.default_rng(5))
    c = RandomDetector().detect(_obs(), np.random.default_rng(6))
    np.testing.assert_array_equal(a.T_world_grasp, b.T_world_grasp)
    assert not np.allclose(a.T_world_grasp, c.T_world_grasp)


def test_its_policy_adds_no_post_processing():
    from hggd_sim.detectors.registry import load_policy, make_detector

    detector = make_detector(load_policy("random"))
    via_policy = detector.detect(_obs(), np.random.default_rng(11))
    plain = RandomDetector(RandomSettings()).detect(_obs(), np.random.default_rng(11))
    assert detector.pipeline.names == [] and len(via_policy) == RandomSettings().n_grasps
    assert np.array_equal(via_policy.T_world_grasp, plain.T_world_grasp)


def test_an_empty_view_gives_no_grasp():
    obs = _obs()
    empty = Observation(obs.rgb, np.zeros_like(obs.depth_m), obs.K, obs.T_world_camera)
    assert len(RandomDetector().detect(empty, np.random.default_rng(0))) == 0
