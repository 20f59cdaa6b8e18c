"""Training targets: the GHM's heatmap and grid targets, and NMG's per-region anchor targets.

Image targets (hggd-facts.md, "Label encoding"), from the labels of one view:

* heatmap: a Gaussian (std 3.5 px, cut at a 10 px radius) at every label centre, merged
  by max, so each centre pixel holds 1;
* grid (cell 8 px, one slot per theta bin ``floor((theta + pi/2) / (pi/k_a))``): theta
  offset = the fraction within the bin - 0.5, width = ln(w_px / 50), depth = d / 40 mm,
  each averaged over the labels sharing (cell, bin); class target ``2 sigmoid(count) - 1``.

Region targets (:func:`region_targets`): the labels whose centres lie within
``local_radius_m`` (2 cm) of the region centre. For anchor a with rotation
``R_a = R0 Rz(gamma_a) Ry(beta_a)`` and a label rotation R_l, the distance is
``d = 1 - |q_a . q_l|``, the smaller over the label and its symmetric twin. The soft label
is ``max_l clip(1 - d / tau, 0, 1)`` with tau = 0.1, the coverage threshold of the CR
metric, so an anchor earns credit only where it would cover the label. (The authors' soft
label, 1 - d, never falls below about 0.3 for any rotation and barely separates anchors.)
The offset target of an anchor is ``R0^T (c_l - c) / 2 cm`` for its rotation-nearest
label, supervised where the soft label exceeds 0.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from hggd_sim.detectors.hggd.model_config import ModelConfig

HEAT_SIGMA_PX = 3.5
HEAT_RADIUS_PX = 10
OFFSET_MASK_SOFT = 0.5


def heatmap_target(u: np.ndarray, v: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) float32 max-merged Gaussians at the pixels nearest to (u, v)."""
    h, w = shape
    out = np.zeros(shape, dtype=np.float32)
    r = HEAT_RADIUS_PX
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    blob = np.exp(-(dx**2 + dy**2) / (2 * HEAT_SIGMA_PX**2)).astype(np.float32)
    blob[dx**2 + dy**2 > r * r] = 0.0
    for cu, cv in zip(np.rint(u).astype(int), np.rint(v).astype(int)):
        if not (0 <= cu < w and 0 <= cv < h):
            continue
        y0, y1, x0, x1 = max(cv - r, 0), min(cv + r + 1, h), max(cu - r, 0), min(cu + r + 1, w)
        patch = blob[y0 - cv + r : y1 - cv + r, x0 - cu + r : x1 - cu + r]
        np.maximum(out[y0:y1, x0:x1], patch, out=out[y0:y1, x0:x1])
    return out


@dataclass(frozen=True)
class GridTargets:
    """Targets of the four grid heads, each (k_a, rows, cols) float32, and their mask.

    Attributes:
        cls: class targets (0 where no label).
        theta_offset, width, depth: regression targets, valid where ``mask``.
        mask: bool, (cell, bin) slots holding at least one label.
    """

    cls: np.ndarray
    theta_offset: np.ndarray
    width: np.ndarray
    depth: np.ndarray
    mask: np.ndarray


def grid_targets(
    u: np.ndarray,
    v: np.ndarray,
    theta: np.ndarray,
    width_px: np.ndarray,
    depth_offset_m: np.ndarray,
    config: ModelConfig,
) -> GridTargets:
    """The grid targets of one view's labels (theta in [-pi/2, pi/2))."""
    k, cell = config.theta_bins, config.cell_px
    rows, cols = config.grid_shape
    r = np.clip(np.rint(v).astype(int) // cell, 0, rows - 1)
    c = np.clip(np.rint(u).astype(int) // cell, 0, cols - 1)
    pos = (np.asarray(theta) + np.pi / 2.0) / (np.pi / k)
    b = np.clip(np.floor(pos).astype(int), 0, k - 1)
    slot = np.ravel_multi_index((b, r, c), (k, rows, cols))
    size = k * rows * cols
    count = np.bincount(slot, minlength=size).astype(np.float64)
    has = count > 0

    def mean(values: np.ndarray) -> np.ndarray:
        total = np.bincount(slot, weights=values, minlength=size)
        return np.where(has, total / np.maximum(count, 1.0), 0.0).reshape(k, rows, cols).astype(np.float32)

    cls = np.where(has, 2.0 / (1.0 + np.exp(-count)) - 1.0, 0.0).reshape(k, rows, cols).astype(np.float32)
    return GridTargets(
        cls,
        mean(pos - b - 0.5),
        mean(np.log(np.maximum(np.asarray(width_px, float), 1e-3) / config.width_unit_px)),
        mean(np.asarray(depth_offset_m, float) / config.depth_scale_m),
        has.reshape(k, rows, cols),
    )


def anchor_rotations(gamma: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """(A, 3, 3) Rz(gamma) Ry(beta) for paired angles."""
    return Rotation.from_euler("ZY", np.stack([gamma, beta], axis=1)).as_matrix()


_RX_PI = np.diag([1.0, -1.0, -1.0])


def quat_abs_dot(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """(A, L) |q_a . q_b| of every pair, the larger over R_b and its symmetric twin."""
    tr = np.einsum("aji,lji->al", R_a, R_b)
    tr_twin = np.einsum("aji,lji->al", R_a, R_b @ _RX_PI)
    best = np.maximum(tr, tr_twin)
    return np.sqrt(np.clip(best + 1.0, 0.0, 4.0) / 4.0)


@dataclass(frozen=True)
class RegionTargets:
    """Targets of R regions.

    Attributes:
        soft: (R, A) float32 anchor soft labels in [0, 1].
        offset: (R, A, 3) float32 centre-offset targets (R0 frame, offset units).
        offset_mask: (R, A) bool.
        matched: (M, 2) gamma and beta (R0 frame) of the labels matched to regions, for
            anchor shifting (only labels whose residual roll about the approach is small).
    """

    soft: np.ndarray
    offset: np.ndarray
    offset_mask: np.ndarray
    matched: np.ndarray


def region_targets(
    centre_m: np.ndarray,
    R0: np.ndarray,
    label_T_camera: np.ndarray,
    anchor_gamma: np.ndarray,
    anchor_beta: np.ndarray,
    config: ModelConfig,
    max_roll_rad: float = np.radians(30.0),
) -> RegionTargets:
    """Per-region anchor and offset targets (module docstring).

    Args:
        centre_m: (R, 3) region centres, camera frame.
        R0: (R, 3, 3) their base frames.
        label_T_camera: (L, 4, 4) the view's labels in the camera frame.
        anchor_gamma, anchor_beta: (A,) angles of each anchor class.
    """
    n_r, n_a = len(centre_m), len(anchor_gamma)
    soft = np.zeros((n_r, n_a), np.float32)
    offset = np.zeros((n_r, n_a, 3), np.float32)
    mask = np.zeros((n_r, n_a), bool)
    matched: list[np.ndarray] = []
    if n_r == 0 or len(label_T_camera) == 0:
        return RegionTargets(soft, offset, mask, np.zeros((0, 2)))
    A = anchor_rotations(anchor_gamma, anchor_beta)
    label_c, label_R = label_T_camera[:, :3, 3], label_T_camera[:, :3, :3]
    for i in range(n_r):
        near = np.flatnonzero(np.linalg.norm(label_c - centre_m[i], axis=1) < config.local_radius_m)
        if len(near) == 0:
            continue
        local_R = np.einsum("ji,ljk->lik", R0[i], label_R[near])  # R0^T R_l
        dot = quat_abs_dot(A, local_R)  # (A, L)
        d = 1.0 - dot
        soft[i] = np.clip(1.0 - d / config.soft_label_tau, 0.0, 1.0).max(axis=1)
        nearest = np.argmin(d, axis=1)
        offset[i] = (label_c[near][nearest] - centre_m[i]) @ R0[i] / config.offset_scale_m
        mask[i] = soft[i] > OFFSET_MASK_SOFT
        matched.append(_gamma_beta(local_R, max_roll_rad))
    return RegionTargets(soft, offset, mask, np.concatenate(matched) if matched else np.zeros((0, 2)))


def _gamma_beta(local_R: np.ndarray, max_roll_rad: float) -> np.ndarray:
    """(M, 2) (gamma, beta) of R = Rz Ry Rx(roll), twin with the smaller roll, small rolls only."""
    zyx = Rotation.from_matrix(local_R).as_euler("ZYX")
    zyx_twin = Rotation.from_matrix(local_R @ _RX_PI).as_euler("ZYX")
    use_twin = np.abs(zyx_twin[:, 2]) < np.abs(zyx[:, 2])
    best = np.where(use_twin[:, None], zyx_twin, zyx)
    ok = (
        (np.abs(best[:, 2]) < max_roll_rad)
        & (np.abs(best[:, 0]) < np.pi / 2)
        & (np.abs(best[:, 1]) < np.pi / 2)
    )
    return best[ok][:, :2]


def one_hot_targets(soft: np.ndarray) -> np.ndarray:
    """The single-label ablation: 1 at each region's best anchor where it has any credit."""
    out = np.zeros_like(soft)
    rows = np.flatnonzero(soft.max(axis=1) > 0)
    out[rows, soft[rows].argmax(axis=1)] = 1.0
    return out
