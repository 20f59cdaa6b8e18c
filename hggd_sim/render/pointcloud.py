"""Back-projection of depth images to point clouds."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from hggd_sim.transforms import apply


@lru_cache(maxsize=8)
def _rays(width: int, height: int, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u, dtype=np.float64)], axis=-1)
    rays.setflags(write=False)
    return rays.astype(np.float32)


def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) float32 rays with z = 1 in the camera frame (cached per camera)."""
    return _rays(width, height, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))


def depth_to_points(depth_m: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Back-project valid pixels.

    Returns:
        points: (N, 3) float32, camera frame (OpenCV), metres.
        pixels: (N, 2) int64 (v, u) row and column of each point.
    """
    h, w = depth_m.shape
    valid = depth_m > 0
    rays = pixel_rays(K, w, h)
    points = rays[valid] * depth_m[valid][:, None]
    return points, np.argwhere(valid)


def depth_to_world_points(depth_m: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """(N, 3) float64 world-frame points of every valid pixel."""
    points, _ = depth_to_points(depth_m, K)
    return apply(T_world_camera, points.astype(np.float64))
