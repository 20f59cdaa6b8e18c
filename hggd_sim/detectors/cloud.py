"""The observed point cloud of a non-privileged detector: back-project, crop, voxelise, normals.

Only the depth image, the intrinsics K and the camera pose are used (RGB is not). The crop
keeps the workspace polygon of :class:`ExecutionLimits`, widened by ``crop_margin_m`` so
that objects across its border keep their far side (grasp centres must still lie inside
the polygon), above its table top (a real robot knows its table and workspace); that also
removes the table plane: points less than ``min_height_m`` above the table top go.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from hggd_sim.detectors.filters import ExecutionLimits, workspace_depth_m
from hggd_sim.errors import ConfigError
from hggd_sim.render.observation import Observation
from hggd_sim.render.pointcloud import depth_to_points


@dataclass(frozen=True)
class CloudSettings:
    """How the observed cloud is prepared.

    Attributes:
        crop_margin_m: the crop is the workspace polygon widened by this on every side, metres.
        min_height_m: points at most this far above the table top are dropped (the table).
        max_height_m: points higher than this above the table are dropped.
        voxel_m: side of the downsampling voxel, metres (one averaged point per voxel).
        normal_neighbors: k nearest neighbours of the PCA normal estimate.
    """

    crop_margin_m: float = 0.1
    min_height_m: float = 0.005
    max_height_m: float = 0.3
    voxel_m: float = 0.004
    normal_neighbors: int = 16

    def validate(self) -> None:
        if self.crop_margin_m < 0.0:
            raise ConfigError("", "crop_margin_m", "must be >= 0")
        if not self.max_height_m > self.min_height_m:
            raise ConfigError("", "max_height_m", "must be greater than min_height_m")
        if self.voxel_m <= 0.0:
            raise ConfigError("", "voxel_m", f"must be positive, got {self.voxel_m}")
        if self.normal_neighbors < 3:
            raise ConfigError("", "normal_neighbors", "must be at least 3")


@dataclass(frozen=True)
class ObservedCloud:
    """A cropped, downsampled world-frame cloud with normals.

    Attributes:
        points: (M, 3) float64 world points, metres.
        normals: (M, 3) float64 unit normals, each facing the camera.
        curvature: (M,) surface variation (see :class:`SurfaceEstimate`).
        camera_position: (3,) the camera centre in the world, metres.
        tree: a KD-tree over ``points``.
    """

    points: np.ndarray
    normals: np.ndarray
    curvature: np.ndarray
    camera_position: np.ndarray
    tree: cKDTree

    def __len__(self) -> int:
        return len(self.points)


def cropped_world_points(obs: Observation, settings: CloudSettings, limits: ExecutionLimits) -> np.ndarray:
    """(N, 3) float64 world points of the valid pixels inside the widened workspace polygon."""
    points, _ = depth_to_points(obs.depth_m, obs.K)
    return crop_to_workspace(points, obs.T_world_camera, settings, limits)


def crop_to_workspace(
    points_camera: np.ndarray, T_world_camera: np.ndarray, settings: CloudSettings, limits: ExecutionLimits
) -> np.ndarray:
    """(N, 3) float64 world points of camera-frame points inside the widened workspace polygon."""
    T = np.asarray(T_world_camera).astype(np.float32)
    world = np.asarray(points_camera, dtype=np.float32) @ T[:3, :3].T + T[:3, 3]
    height = world[:, 2] - limits.table_top_z
    keep = (
        (workspace_depth_m(world[:, :2], limits) >= -settings.crop_margin_m)
        & (height > settings.min_height_m)
        & (height <= settings.max_height_m)
    )
    return world[keep].astype(np.float64)


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """(M, 3) the mean of the points in each occupied voxel of side ``voxel_m`` (sorted by voxel)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return points
    cell = np.floor(points / voxel_m).astype(np.int64)
    cell -= cell.min(axis=0)
    dims = cell.max(axis=0) + 1
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, weights=points[:, i]) for i in range(3)], axis=1)
    return sums / counts[:, None]


class SurfaceEstimate(NamedTuple):
    """Result of :func:`estimate_normals`.

    Attributes:
        normals: (M, 3) unit normals, each facing the viewpoint.
        curvature: (M,) surface variation lambda_0 / (lambda_0 + lambda_1 + lambda_2) of
            the neighbourhood's covariance: 0 on a plane, up to 1/3; about 0.003 on the
            curved objects here and 0.05-0.1 within a voxel of a box edge.
    """

    normals: np.ndarray
    curvature: np.ndarray


def estimate_normals(
    points: np.ndarray, viewpoint: np.ndarray, k: int = 16, tree: cKDTree | None = None
) -> SurfaceEstimate:
    """Unit normals (and surface variation) by PCA over the k nearest neighbours.

    The normal is the eigenvector of the smallest eigenvalue of the neighbourhood's
    covariance, its sign chosen so that it points towards the viewpoint (the camera).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return SurfaceEstimate(np.zeros((0, 3)), np.zeros(0))
    tree = cKDTree(points) if tree is None else tree
    k = min(k, len(points))
    _, idx = tree.query(points, k=k)
    nbrs = points[idx.reshape(len(points), k)]
    centred = nbrs - nbrs.mean(axis=1, keepdims=True)
    cov = np.einsum("mki,mkj->mij", centred, centred)
    vals, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    facing = np.einsum("mi,mi->m", normals, np.asarray(viewpoint, dtype=np.float64) - points)
    curvature = np.clip(vals[:, 0], 0.0, None) / np.maximum(vals.sum(axis=1), 1e-30)
    return SurfaceEstimate(np.where(facing[:, None] < 0.0, -normals, normals), curvature)


def observed_cloud(obs: Observation, settings: CloudSettings, limits: ExecutionLimits) -> ObservedCloud:
    """Back-project, crop, voxelise and estimate normals (see the module docstring)."""
    points = voxel_downsample(cropped_world_points(obs, settings, limits), settings.voxel_m)
    camera = np.asarray(obs.T_world_camera[:3, 3], dtype=np.float64)
    tree = cKDTree(points)
    surface = estimate_normals(points, camera, settings.normal_neighbors, tree)
    return ObservedCloud(points, surface.normals, surface.curvature, camera, tree)
