"""Grasp non-maximum suppression and symmetric rotation distances.

Two grasps are duplicates when their centres are within a translation threshold AND their
rotations within an angle threshold, the angle taken as the minimum over the grasp and its
symmetric twin (rotated by pi about the approach axis), since the 2F-85 looks the same.
Defaults follow the labels (1 cm / 30 degrees, see LABEL_NMS); HGGD's detector uses 3 cm / 30 degrees
(:data:`DETECTOR_NMS`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from hggd_sim.grasp.grasps import Grasps


@dataclass(frozen=True)
class NmsThresholds:
    """Attributes: translation_m (metres) and rotation_rad (radians), both strict (<)."""

    translation_m: float = 0.02
    rotation_rad: float = float(np.radians(60.0))


#: Scene-label NMS. The HGGD authors used 2 cm / 60 degrees; in this project's tight 6-8
#: object piles that leaves only 8-16 labels per scene (measured on seeded pile and packed
#: scenes), too sparse for the heatmap targets, so labels keep 1 cm / 30 degrees (13-52).
LABEL_NMS = NmsThresholds(0.01, float(np.radians(30.0)))
DETECTOR_NMS = NmsThresholds(0.03, float(np.radians(30.0)))


def rotation_distance(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Geodesic angle (radians, in [0, pi]) between grasp rotations, gripper symmetry included.

    Args:
        R_a, R_b: (..., 3, 3) rotations (broadcast against each other).

    Returns:
        (...,) min(angle(R_a, R_b), angle(R_a, R_b Rx(pi))).
    """
    M = np.einsum("...ji,...jk->...ik", R_a, R_b)  # R_a^T R_b
    d0, d1, d2 = M[..., 0, 0], M[..., 1, 1], M[..., 2, 2]
    # trace(M) = 1 + 2 cos(angle); trace(M diag(1, -1, -1)) for the twin.
    cos = 0.5 * (np.maximum(d0 + d1 + d2, d0 - d1 - d2) - 1.0)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def quaternion_distance(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """HGGD's rotation distance ``1 - |q_a . q_b|``, minimised over the symmetric twin.

    Args:
        q_a, q_b: (..., 4) unit quaternions (w, x, y, z), broadcast against each other.

    Returns:
        (...,) in [0, 1]; 0 for the same grasp (or its twin), 1 - cos(angle / 2) in general.
    """
    q_a = np.asarray(q_a, dtype=np.float64)
    q_b = np.asarray(q_b, dtype=np.float64)
    # q_b * (0, 1, 0, 0): rotation by pi about the grasp's own x axis.
    w, x, y, z = np.moveaxis(q_b, -1, 0)
    twin = np.stack([-x, w, z, -y], axis=-1)
    dot = np.abs(np.sum(q_a * q_b, axis=-1))
    dot_twin = np.abs(np.sum(q_a * twin, axis=-1))
    return 1.0 - np.minimum(np.maximum(dot, dot_twin), 1.0)


def nms_indices(
    T_world_grasp: np.ndarray, score: np.ndarray, thresholds: NmsThresholds = LABEL_NMS
) -> np.ndarray:
    """Greedy NMS: indices of the kept grasps, best score first.

    Visits grasps in descending score (stable for ties); keeps one unless an already kept
    grasp is within ``translation_m`` of its centre and ``rotation_rad`` of its rotation.

    Args:
        T_world_grasp: (N, 4, 4) grasp frames.
        score: (N,) higher is better.
        thresholds: translation and rotation thresholds.
    """
    T = np.asarray(T_world_grasp, dtype=np.float64).reshape(-1, 4, 4)
    order = np.argsort(-np.asarray(score, dtype=np.float64), kind="stable")
    if len(order) == 0:
        return order.astype(np.int64)
    centers, R = T[:, :3, 3], T[:, :3, :3]
    tree = cKDTree(centers)
    suppressed = np.zeros(len(T), dtype=bool)
    kept = []
    for i in order:
        if suppressed[i]:
            continue
        kept.append(i)
        near = np.asarray(tree.query_ball_point(centers[i], thresholds.translation_m), dtype=int)
        near = near[~suppressed[near]]
        close = np.linalg.norm(centers[near] - centers[i], axis=1) < thresholds.translation_m
        near = near[close]
        suppressed[near[rotation_distance(R[i], R[near]) < thresholds.rotation_rad]] = True
        suppressed[i] = True
    return np.asarray(kept, dtype=np.int64)


def grasp_nms(grasps: Grasps, thresholds: NmsThresholds = LABEL_NMS) -> Grasps:
    """The grasps that survive :func:`nms_indices`, best first."""
    return grasps[nms_indices(grasps.T_world_grasp, grasps.score, thresholds)]
