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

from hggd_sim.grasp.codec import project, surface_depth_at
from hggd_sim.grasp.gripper import BOX_NAMES, gripper_boxes
from hggd_sim.render.pointcloud import pixel_rays
from hggd_sim.transforms import apply, invert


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


#: The boxes of :func:`occluded_finger_points`: the fingers, where HGGD's misses collide.
FINGER_BOXES = ("right_pad", "right_follower", "left_pad", "left_follower")


def occluded_finger_points(
    T_world_grasp: np.ndarray,
    width_m: np.ndarray | float,
    depth_m: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    band_m: float = 0.025,
    surface_m: float = 0.005,
    table_top_z: float = 0.0,
    spacing_m: float = 0.005,
) -> np.ndarray:
    """(N,) int64, finger sample points just behind the observed surface, in unseen space.

    A single depth image sees only the front of each object. The space up to ``band_m``
    behind an observed surface point is taken as occupied (as the negative band of a
    truncated signed distance field is): a finger placed there is inside the object whose
    front the camera saw. Points less than ``surface_m`` behind the surface count as on it
    (depth noise); pixels that see the table are not objects (the table is checked apart).
    The finger boxes (``FINGER_BOXES`` at ``width_m``) are sampled every ``spacing_m``.
    """
    T = np.asarray(T_world_grasp, dtype=np.float64).reshape(-1, 4, 4)
    n = len(T)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    boxes = gripper_boxes(np.broadcast_to(np.asarray(width_m, dtype=np.float64), (n,)))
    pick = [BOX_NAMES.index(name) for name in FINGER_BOXES]
    centre, half = boxes.center[:, pick], boxes.half_extent[:, pick]  # (N, F, 3)
    # A unit lattice per box, scaled to each box (the boxes' sizes barely change with width).
    counts = np.maximum(np.ceil(2.0 * half[0] / spacing_m).astype(int) + 1, 2)  # (F, 3)
    samples = []
    for f, (cx, cy, cz) in enumerate(counts):
        grid = np.stack(np.meshgrid(*(np.linspace(-1, 1, c) for c in (cx, cy, cz)), indexing="ij"), -1)
        samples.append(centre[:, f, None] + half[:, f, None] * grid.reshape(1, -1, 3))
    local = np.concatenate(samples, axis=1)  # (N, P, 3) grasp frame
    world = np.einsum("nij,npj->npi", T[:, :3, :3], local) + T[:, None, :3, 3]
    T_wc = np.asarray(T_world_camera, dtype=np.float64)
    cam = apply(invert(T_wc), world.reshape(-1, 3))
    z = cam[:, 2]
    ahead = z > 0
    u, v = np.full(len(z), -1.0), np.full(len(z), -1.0)
    u[ahead], v[ahead] = project(cam[ahead], K)
    d = surface_depth_at(depth_m, u, v)  # 0 outside the image
    # World height of the observed surface at each pixel: table pixels are not objects.
    h, w = depth_m.shape
    col, row = np.clip(np.rint(u), 0, w - 1).astype(int), np.clip(np.rint(v), 0, h - 1).astype(int)
    surface_z = (pixel_rays(K, w, h)[row, col] @ T_wc[2, :3]) * d + T_wc[2, 3]
    hidden = ahead & (d > 0) & (z > d + surface_m) & (z < d + band_m) & (surface_z > table_top_z + surface_m)
    return hidden.reshape(n, -1).sum(axis=1)
