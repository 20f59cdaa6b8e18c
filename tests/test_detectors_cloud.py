"""The observed cloud: crop, voxels, normals and surface variation; the jaw-profile runs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hggd_sim.detectors.cloud import (
    CloudSettings,
    cropped_world_points,
    estimate_normals,
    observed_cloud,
    voxel_downsample,
)
from hggd_sim.detectors.cloud_candidates import _first_run
from hggd_sim.detectors.filters import ExecutionLimits
from hggd_sim.render.observation import Observation

K = np.array([[100.0, 0.0, 31.5], [0.0, 100.0, 23.5], [0.0, 0.0, 1.0]])


def _top_down_obs(height_m: float = 0.5) -> Observation:
    """A camera ``height_m`` above the origin looking straight down at the table (z = 0),
    with a 4 cm high block under the central 20 x 20 pixels."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # OpenCV axes: z forward = world -z
    T[2, 3] = height_m
    depth = np.full((48, 64), height_m, dtype=np.float32)
    depth[14:34, 22:42] = height_m - 0.04
    depth[0, 0] = 0.0  # an invalid pixel
    return Observation(np.zeros((48, 64, 3), np.uint8), depth, K, T)


def test_crop_removes_the_table_and_keeps_the_block():
    obs = _top_down_obs()
    points = cropped_world_points(obs, CloudSettings(crop_margin_m=0.0), ExecutionLimits())
    assert len(points) == 20 * 20
    np.testing.assert_allclose(points[:, 2], 0.04, atol=1e-6)
    # The pixel grid maps to the world: the block spans 20 px at f = 100 px, depth 0.46 m.
    np.testing.assert_allclose(np.ptp(points[:, 0]), 19 * 0.46 / 100, rtol=1e-5)


def test_crop_keeps_to_the_workspace_polygon_and_its_margin():
    obs = _top_down_obs()
    small = ExecutionLimits(workspace_xy_m=((0.01, -0.02), (0.05, -0.02), (0.05, 0.02), (0.01, 0.02)))
    points = cropped_world_points(obs, CloudSettings(crop_margin_m=0.0), small)
    assert len(points) > 0
    assert np.all(np.abs(points[:, 0] - 0.03) <= 0.02 + 1e-6) and np.all(np.abs(points[:, 1]) <= 0.02 + 1e-6)
    # A triangle keeps the block's points on its side of the diagonal x + y = 0; a margin
    # widens it by that distance.
    block = cropped_world_points(obs, CloudSettings(crop_margin_m=0.0), ExecutionLimits())
    triangle = ExecutionLimits(workspace_xy_m=((-0.1, -0.1), (0.1, -0.1), (-0.1, 0.1)))
    inside = cropped_world_points(obs, CloudSettings(crop_margin_m=0.0), triangle)
    wider = cropped_world_points(obs, CloudSettings(crop_margin_m=0.01), triangle)
    assert 0 < len(inside) < len(wider) < len(block)
    assert np.all(inside[:, 0] + inside[:, 1] <= 1e-6)
    assert np.all((wider[:, 0] + wider[:, 1]) / np.sqrt(2) <= 0.01 + 1e-6)


def test_voxel_downsample_averages_each_voxel():
    points = np.array([[0.001, 0.001, 0.001], [0.003, 0.003, 0.003], [0.011, 0.0, 0.0]])
    out = voxel_downsample(points, 0.005)
    np.testing.assert_allclose(out, [[0.002, 0.002, 0.002], [0.011, 0.0, 0.0]])
    assert voxel_downsample(np.zeros((0, 3)), 0.005).shape == (0, 3)


@settings(max_examples=20, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.2, 1.0), st.booleans())
def test_normals_of_a_plane_face_the_viewpoint(a, b, c, below):
    normal = np.array([a, b, c]) / np.linalg.norm([a, b, c])
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    grid = np.stack(np.meshgrid(np.arange(10), np.arange(10)), -1).reshape(-1, 2) * 0.004
    points = grid[:, :1] * u + grid[:, 1:] * v
    viewpoint = (-1.0 if below else 1.0) * normal
    est = estimate_normals(points, viewpoint, k=9)
    expected = -normal if below else normal
    np.testing.assert_allclose(est.normals, np.broadcast_to(expected, est.normals.shape), atol=1e-6)
    np.testing.assert_allclose(est.curvature, 0.0, atol=1e-9)


def test_curvature_is_high_at_an_edge_only():
    grid = np.stack(np.meshgrid(np.arange(12), np.arange(12)), -1).reshape(-1, 2) * 0.004
    top = np.c_[grid, np.zeros(len(grid))]  # z = 0, x, y in [0, 44] mm
    side = np.c_[grid[:, 0], np.zeros(len(grid)), -grid[:, 1] - 0.004]  # the face y = 0, below
    points = np.vstack([top, side])
    est = estimate_normals(points, [0.5, -0.5, 1.0], k=16)
    far_from_edge = (points[:, 1] > 0.02) | (points[:, 2] < -0.02)
    at_edge = (np.abs(points[:, 1]) < 0.001) & (np.abs(points[:, 2]) < 0.001)
    assert est.curvature[far_from_edge].max() < 1e-9
    assert est.curvature[at_edge].min() > 0.02


def test_observed_cloud_is_consistent():
    cloud = observed_cloud(_top_down_obs(), CloudSettings(voxel_m=0.01), ExecutionLimits())
    assert cloud.points.shape == cloud.normals.shape == (len(cloud), 3)
    assert cloud.curvature.shape == (len(cloud),)
    np.testing.assert_allclose(cloud.camera_position, [0.0, 0.0, 0.5])
    flat = cloud.curvature < 1e-6  # the block top, away from its rim
    np.testing.assert_allclose(cloud.normals[flat], np.broadcast_to([0, 0, 1.0], (flat.sum(), 3)), atol=1e-6)


def test_first_run_stops_at_the_first_wide_gap_in_each_group():
    group = np.array([0, 0, 0, 0, 1, 1, 1, 2])
    value = np.array([0.0, 0.004, 0.02, 0.021, -0.002, 0.006, 0.012, 0.5])
    np.testing.assert_array_equal(
        _first_run(group, value, gap=0.01), [True, True, False, False, True, True, True, True]
    )


@pytest.mark.parametrize("bad", [{"voxel_m": 0.0}, {"normal_neighbors": 2}, {"max_height_m": 0.001}])
def test_cloud_settings_validate(bad):
    from hggd_sim.config import from_table
    from hggd_sim.errors import ConfigError

    with pytest.raises(ConfigError) as info:
        from_table(CloudSettings, bad, "test.toml")
    assert info.value.field == next(iter(bad))
