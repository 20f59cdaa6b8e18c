"""Observed points inside the 2F-85's collision boxes: the exact gripper against a point cloud.

:func:`hggd_sim.grasp.gripper_collision.point_cloud_collisions` is HGGD's check with simple finger
boxes. The 2F-85 is wider than its pads: open, its follower and coupler links reach
74 mm from the axis against the pads' 51 mm, and its palm is 75 mm across. This check
counts cloud points inside any of the boxes of :meth:`~hggd_sim.grasp.gripper.GripperModel.boxes`
at a given opening, e.g. fully open for the approach. Points between the jaws are in no
box, so an object to be grasped does not count against its grasp.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import chain

import numpy as np
from scipy.spatial import cKDTree

from hggd_sim.grasp.gripper import GripperBoxes, GripperModel
from hggd_sim.render.pointcloud import pixel_rays
from hggd_sim.transforms import invert


def gripper_box_point_counts(
    T_world_grasp: np.ndarray,
    opening_m: np.ndarray | float,
    points: np.ndarray,
    tree: cKDTree | None = None,
    grasps_per_batch: int = 256,
    names: tuple[str, ...] | None = None,
    inflate_m: float = 0.0,
    *,
    gripper: GripperModel,
) -> np.ndarray:
    """(N,) int64, how many of the points lie inside some gripper box of each grasp.

    Args:
        T_world_grasp: (N, 4, 4) grasp frames (any frame of ``points``).
        opening_m: (N,) or scalar opening at which the gripper is placed, metres.
        points: (M, 3) points in the same frame, metres.
        tree: a KD-tree over ``points`` (built if not given).
        grasps_per_batch: grasps handled per vectorised batch (bounds memory).
        names: the boxes checked (of ``gripper.box_names``; None: all).
        inflate_m: each box grows by this on every side: a point closer than that to a
            box counts as inside it (a clearance margin).
        gripper: the gripper whose boxes are placed.
    """
    T = np.asarray(T_world_grasp, dtype=np.float64).reshape(-1, 4, 4)
    n = len(T)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    counts = np.zeros(n, dtype=np.int64)
    if n == 0 or len(points) == 0:
        return counts
    boxes = _boxes(opening_m, n, gripper)
    pick = [gripper.box_names.index(name) for name in (gripper.box_names if names is None else names)]
    half = boxes.half_extent[:, pick] + inflate_m  # (N, B, 3), grasp frame
    R = T[:, :3, :3]
    centre = np.einsum("nij,nbj->nbi", R, boxes.center[:, pick]) + T[:, None, :3, 3]  # world
    tree = cKDTree(points) if tree is None else tree
    n_box = len(pick)
    for start in range(0, n, grasps_per_batch):
        idx = np.arange(start, min(n, start + grasps_per_batch))
        # One ball query per box (its circumscribed sphere), then the exact box test.
        c, h = centre[idx].reshape(-1, 3), half[idx].reshape(-1, 3)
        near = tree.query_ball_point(c, np.linalg.norm(h, axis=1), return_sorted=False)
        sizes = np.fromiter(map(len, near), dtype=np.int64, count=len(near))
        total = int(sizes.sum())
        if total == 0:
            continue
        box = np.repeat(np.arange(len(near)), sizes)
        pt = np.fromiter(chain.from_iterable(near), dtype=np.int64, count=total)
        g = box // n_box  # grasp, within the batch
        q = np.einsum("pi,pij->pj", points[pt] - c[box], R[idx[g]])  # from the box centre, grasp axes
        inside = np.all(np.abs(q) <= h[box], axis=1)
        # A point inside two overlapping boxes counts once.
        key = np.unique(g[inside] * len(points) + pt[inside])
        counts[idx] = np.bincount(key // len(points), minlength=len(idx))
    return counts


def _boxes(opening_m: np.ndarray | float, n: int, gripper: GripperModel) -> GripperBoxes:
    """The gripper's boxes of n grasps; one opening for all is computed once."""
    opening = np.asarray(opening_m, dtype=np.float64)
    if opening.ndim == 0:
        one = gripper.boxes(opening)
        center, half = (np.broadcast_to(a, (n, *a.shape)) for a in (one.center, one.half_extent))
        return GripperBoxes(one.names, center, half)
    return gripper.boxes(np.broadcast_to(opening, (n,)))


@lru_cache(maxsize=8)
def _unit_lattices(counts: tuple[tuple[int, int, int], ...]) -> tuple[np.ndarray, np.ndarray]:
    """For lattices of ``counts`` points per axis spanning [-1, 1]^3, one after another: each
    point's lattice index (P,) and its coordinates (P, 3)."""
    grids = [
        np.stack(np.meshgrid(*(np.linspace(-1, 1, c) for c in shape), indexing="ij"), -1).reshape(-1, 3)
        for shape in counts
    ]
    box, unit = np.repeat(np.arange(len(grids)), [len(g) for g in grids]), np.concatenate(grids)
    box.setflags(write=False)
    unit.setflags(write=False)
    return box, unit


#: The boxes of :func:`occluded_finger_points`: the fingers, where HGGD's misses collide.
FINGER_BOXES = tuple(
    f"{side}_{part}"
    for side in ("right", "left")
    for part in ("pad", "follower_top", "follower_mid", "follower_tip")
)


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
    *,
    gripper: GripperModel,
) -> np.ndarray:
    """(N,) int64, finger sample points just behind the observed surface, in unseen space.

    A single depth image sees only the front of each object. The space up to ``band_m``
    behind an observed surface point is taken as occupied (as the negative band of a
    truncated signed distance field is): a finger placed there is inside the object whose
    front the camera saw. Points less than ``surface_m`` behind the surface count as on it
    (depth noise); pixels that see the table are not objects (the table is checked apart).
    The finger boxes (``FINGER_BOXES`` of ``gripper`` at ``width_m``) are sampled every
    ``spacing_m``.
    """
    T = np.asarray(T_world_grasp, dtype=np.float64).reshape(-1, 4, 4)
    n = len(T)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    boxes = _boxes(width_m, n, gripper)
    pick = [gripper.box_names.index(name) for name in FINGER_BOXES]
    centre, half = boxes.center[:, pick], boxes.half_extent[:, pick]  # (N, F, 3)
    # A unit lattice per box, scaled to each box (the boxes' sizes barely change with width).
    counts = np.maximum(np.ceil(2.0 * half[0] / spacing_m).astype(int) + 1, 2)  # (F, 3)
    box, unit = _unit_lattices(tuple(map(tuple, counts.tolist())))
    local = centre[:, box] + half[:, box] * unit  # (N, P, 3) grasp frame
    T_wc = np.asarray(T_world_camera, dtype=np.float64)
    T_cg = invert(T_wc) @ T
    cam = (local @ T_cg[:, :3, :3].transpose(0, 2, 1) + T_cg[:, None, :3, 3]).reshape(-1, 3)
    uvw = cam @ np.asarray(K, dtype=np.float64).T
    z = cam[:, 2]
    h, w = depth_m.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        col, row = np.rint(uvw[:, 0] / z), np.rint(uvw[:, 1] / z)
    seen = (z > 0) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    idx = np.flatnonzero(seen)
    col, row = col[idx].astype(np.int64), row[idx].astype(np.int64)
    d = depth_m[row, col].astype(np.float64)
    zi = z[idx]
    behind = (d > 0) & (zi > d + surface_m) & (zi < d + band_m)
    idx, col, row, d = idx[behind], col[behind], row[behind], d[behind]
    # World height of the observed surface at those pixels: table pixels are not objects.
    ray = pixel_rays(K, w, h)[row, col]
    surface_z = (ray @ T_wc[2, :3]) * d + T_wc[2, 3]
    idx = idx[surface_z > table_top_z + surface_m]
    return np.bincount(idx // local.shape[1], minlength=n).astype(np.int64)
