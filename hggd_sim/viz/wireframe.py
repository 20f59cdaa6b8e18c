"""Parallel-jaw gripper wireframes and score colours for drawing grasps (numpy only).

The wireframe lives in the grasp frame (x approach, y closing, z = x cross y, origin at the
grasp centre between the finger pads). It is two line strips:
    fingers: a U through (0, +w/2, 0), (-L, +w/2, 0), (-L, -w/2, 0), (0, -w/2, 0), i.e. the
        two fingers of length L along x, ending at the centre's depth, and the palm bar
        joining them behind;
    stem: from the palm centre (-L, 0, 0) back to (-L - S, 0, 0), against the approach.
"""

from __future__ import annotations

import numpy as np

FINGER_LENGTH_M = 0.04
STEM_LENGTH_M = 0.04

#: Anchor colours of the score colormap, low to high (viridis at 0, 1/4, 1/2, 3/4, 1).
SCORE_COLORMAP = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]],
    dtype=np.float64,
)


def gripper_wireframe(
    width_m: float,
    finger_length_m: float = FINGER_LENGTH_M,
    stem_length_m: float = STEM_LENGTH_M,
) -> tuple[np.ndarray, np.ndarray]:
    """The wireframe of one gripper in the grasp frame.

    Returns:
        fingers: (4, 3) float64, metres, grasp frame: left tip, left base, right base, right tip.
        stem: (2, 3) float64, metres, grasp frame: palm centre, stem end.
    """
    fingers, stem = grasp_wireframes(np.eye(4)[None], np.array([width_m]), finger_length_m, stem_length_m)
    return fingers[0], stem[0]


def grasp_wireframes(
    T_world_grasp: np.ndarray,
    width_m: np.ndarray,
    finger_length_m: float = FINGER_LENGTH_M,
    stem_length_m: float = STEM_LENGTH_M,
) -> tuple[np.ndarray, np.ndarray]:
    """Wireframes of N grasps in the world frame.

    Args:
        T_world_grasp: (N, 4, 4) grasp poses.
        width_m: (N,) jaw openings to draw, metres.

    Returns:
        fingers: (N, 4, 3) world frame, metres.
        stem: (N, 2, 3) world frame, metres.
    """
    T = np.asarray(T_world_grasp, dtype=np.float64).reshape(-1, 4, 4)
    w = np.asarray(width_m, dtype=np.float64).reshape(-1)
    if len(w) != len(T):
        raise ValueError(f"got {len(T)} poses but {len(w)} widths")
    L = float(finger_length_m)
    fingers = np.zeros((len(T), 4, 3))
    fingers[:, :, 0] = [0.0, -L, -L, 0.0]
    fingers[:, :, 1] = 0.5 * w[:, None] * np.array([1.0, 1.0, -1.0, -1.0])
    stem = np.zeros((len(T), 2, 3))
    stem[:, 0, 0] = -L
    stem[:, 1, 0] = -L - float(stem_length_m)
    R, t = T[:, :3, :3], T[:, None, :3, 3]
    return (
        np.einsum("nij,nkj->nki", R, fingers) + t,
        np.einsum("nij,nkj->nki", R, stem) + t,
    )


def score_colors(scores: np.ndarray, low: float | None = None, high: float | None = None) -> np.ndarray:
    """Colours of scores on the viridis-like colormap, low (purple) to high (yellow).

    Args:
        scores: (N,) scores.
        low, high: the scores mapped to the two ends; by default the min and max of
            ``scores``. If high == low every score gets the high end.

    Returns:
        (N, 3) uint8 RGB.
    """
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    if len(s) == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    lo = float(np.min(s)) if low is None else float(low)
    hi = float(np.max(s)) if high is None else float(high)
    u = np.ones_like(s) if hi <= lo else np.clip((s - lo) / (hi - lo), 0.0, 1.0)
    x = u * (len(SCORE_COLORMAP) - 1)
    i = np.minimum(np.floor(x).astype(np.int64), len(SCORE_COLORMAP) - 2)
    f = (x - i)[:, None]
    rgb = (1.0 - f) * SCORE_COLORMAP[i] + f * SCORE_COLORMAP[i + 1]
    return np.round(rgb).astype(np.uint8)
