"""Small rigid-transform helpers. ``T_a_b`` maps points in frame b to frame a."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Build a 4x4 (or batched (N, 4, 4)) transform from rotations (..., 3, 3) and translations (..., 3)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (..., 4, 4)."""
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    return make_T(Rt, -np.einsum("...ij,...j->...i", Rt, t))


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points (N, 3) with one transform (4, 4)."""
    return points @ T[:3, :3].T + T[:3, 3]


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z) to a rotation matrix."""
    q = np.asarray(q, dtype=np.float64)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]]).as_matrix()


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Rotation matrix to a MuJoCo quaternion (w, x, y, z), w >= 0."""
    q = Rotation.from_matrix(R).as_quat()[..., [3, 0, 1, 2]]
    return np.where(q[..., :1] < 0, -q, q)


def pose_to_T(pos: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """A MuJoCo (pos, quat) pair to a 4x4 transform."""
    return make_T(quat_wxyz_to_matrix(quat_wxyz), pos)


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Geodesic angle in radians between rotations (..., 3, 3)."""
    R = np.einsum("...ji,...jk->...ik", R_a, R_b)
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))
