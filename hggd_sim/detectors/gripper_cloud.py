"""Observed points inside the 2F-85's collision boxes: the exact gripper against a point cloud.

:func:`hggd_sim.grasp.collision.point_cloud_collisions` is HGGD's check with simple finger
boxes. The 2F-85 is wider than its pads: open, its follower and coupler links reach
74 mm from the axis against the pads' 51 mm, and its palm is 75 mm across. This check
counts cloud points inside any of the boxes of :func:`hggd_sim.grasp.gripper.gripper_boxes`
at a given opening, e.g. fully open for the approach. Points between the jaws are in no
box, so an object to be grasped does not count against its grasp.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from hggd_sim.grasp.gripper import gripper_boxes


def gripper_box_point_counts(
    T_world_grasp: np.ndarray,
    opening_m: np.ndarray | float,
    points: np.ndarray,
    tree: cKDTree | None = None,
    grasps_per_batch: int = 128,
) -> np.ndarray:
    """(N,) int64, how many of the points lie inside some 2F-85 box of each grasp.

    Args:
        T_world_grasp: (N, 4, 4) grasp frames (any frame of ``points``).
        opening_m: (N,) or scalar opening at which the gripper is placed, metres.
        points: (M, 3) points in the same frame, metres.
        tree: a KD-tree over ``points`` (built if not given).
        grasps_per_batch: grasps handled per vectorised batch (bounds memory).
    """
    T = np.asarray(T_world_grasp, dtype=np.float64).reshape(-1, 4, 4)
    n = len(T)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    counts = np.zeros(n, dtype=np.int64)
    if n == 0 or len(points) == 0:
        return counts
    boxes = gripper_boxes(np.broadcast_to(np.asarray(opening_m, dtype=np.float64), (n,)))
    lower, upper = boxes.lower, boxes.upper  # (N, B, 3), grasp frame
    lo, hi = lower.min(axis=1), upper.max(axis=1)  # (N, 3) bounds of all boxes
    mid = np.einsum("nij,nj->ni", T[:, :3, :3], 0.5 * (lo + hi)) + T[:, :3, 3]  # world
    reach = np.linalg.norm(0.5 * (hi - lo), axis=1)
    tree = cKDTree(points) if tree is None else tree
    for start in range(0, n, grasps_per_batch):
        idx = np.arange(start, min(n, start + grasps_per_batch))
        near = tree.query_ball_point(mid[idx], reach[idx], return_sorted=False)
        sizes = np.fromiter((len(a) for a in near), dtype=np.int64, count=len(idx))
        if sizes.sum() == 0:
            continue
        g = np.repeat(idx, sizes)
        d = points[np.concatenate([np.asarray(a, dtype=np.int64) for a in near])] - T[g, :3, 3]
        q = np.einsum("pi,pij->pj", d, T[g, :3, :3])  # grasp-frame coordinates
        keep = np.all((q >= lo[g]) & (q <= hi[g]), axis=1)
        g, q = g[keep], q[keep]
        inside = np.all((q[:, None] >= lower[g]) & (q[:, None] <= upper[g]), axis=2).any(axis=1)
        counts[idx] = np.bincount(g[inside] - start, minlength=len(idx))
    return counts
