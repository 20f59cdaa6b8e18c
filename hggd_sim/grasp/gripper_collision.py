"""Gripper collision checks: against an observed point cloud and against true geometry.

Two checks, for two kinds of user:

* :func:`point_cloud_collisions` (HGGD's post-processing, for detectors that only see the
  depth image): simple finger boxes and an approach corridor must hold no scene point, and
  the closing region between the jaws should hold some.
* :func:`gripper_hull_collisions` (for the oracle, the labels and the collision-free-rate
  metric): a gripper model's boxes (:class:`~hggd_sim.grasp.gripper.GripperModel`) against
  convex hulls and the table half-space, tested exactly.

The hull test itself (exact, vectorised) lives in :mod:`hggd_sim.grasp.hulls`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from hggd_sim.grasp.gripper import GripperBoxes, GripperModel
from hggd_sim.grasp.hulls import HullSet, boxes_hit_hull

# ---------------------------------------------------------------- point cloud (HGGD style)


@dataclass(frozen=True)
class FingerBoxSpec:
    """The simple gripper of HGGD's point-cloud check, in the grasp frame.

    Fingers span x in [tip - finger_length, tip], |z| <= finger_height / 2, and
    width/2 < |y| <= width/2 + finger_thickness. The approach corridor is the full gripper
    cross-section (|y| <= width/2 + finger_thickness) for ``corridor_m`` behind the fingers.
    The region between the jaws is the fingers' x and z span with |y| <= width/2.

    Attributes:
        finger_length_m: along the approach (HGGD: 0.04).
        finger_thickness_m: along the closing axis (HGGD: 0.01).
        finger_height_m: along grasp z (HGGD: 0.01).
        corridor_m: length of the approach corridor behind the fingers (HGGD: 0.05).
        tip_x_m: grasp-frame x of the fingertips; None places them where the gripper's are
            at each grasp's width (:meth:`~hggd_sim.grasp.gripper.GripperModel.fingertip_x_m`;
            2F-85: 4.5 mm past the centre when open, 17.7 mm when closed).
    """

    finger_length_m: float = 0.04
    finger_thickness_m: float = 0.01
    finger_height_m: float = 0.01
    corridor_m: float = 0.05
    tip_x_m: float | None = None

    @staticmethod
    def for_gripper(gripper: GripperModel) -> FingerBoxSpec:
        """Fingers the size of the gripper's pads (2F-85: 37.5 x 8 x 22 mm), same corridor,
        the tips where the gripper's are at each width."""
        length, thickness, height = gripper.pad_size_m
        return FingerBoxSpec(length, thickness, height, 0.05, None)


class PointCloudCollision(NamedTuple):
    """Result of :func:`point_cloud_collisions`.

    Attributes:
        collision_free: (N,) bool, no point in either finger box or in the corridor.
        points_between: (N,) int64, points in the closing region between the jaws.
    """

    collision_free: np.ndarray
    points_between: np.ndarray

    def accepted(self, min_points_between: int = 3) -> np.ndarray:
        """(N,) HGGD's filter: collision-free and more than 2 points between the jaws."""
        return self.collision_free & (self.points_between >= min_points_between)


#: Grasp-point pairs per batch of :func:`point_cloud_collisions` (bounds its memory: 16 MiB
#: per float64 array).
PAIRS_PER_BATCH = 1 << 21


def point_cloud_collisions(
    T_world_grasp: np.ndarray,
    width_m: np.ndarray | float,
    points: np.ndarray,
    spec: FingerBoxSpec = FingerBoxSpec(),
    grasps_per_batch: int = 512,
    shifts_m: np.ndarray | None = None,
    *,
    gripper: GripperModel,
) -> PointCloudCollision:
    """HGGD-style check of N grasps against M observed points.

    Every point is tested against every grasp: first the slab |z| <= height/2 of each grasp,
    one product for a whole batch of grasps, which leaves a small part of the pairs; then the
    boxes, on those pairs only. The cost grows with N x M. On HGGD's voxelised clouds (5 mm
    voxels leave 1,000-1,500 points, with about 300 grasps) it is 2-3x faster than the
    KD-tree ball query per grasp it replaced, whose Python lists of neighbours dominated.

    Args:
        T_world_grasp: (N, 4, 4) grasp frames, world (or camera: any frame of ``points``).
        width_m: (N,) or scalar jaw opening, metres.
        points: (M, 3) scene points in the same frame, metres (HGGD voxelises them at 1 cm
            first; do that before calling if wanted).
        spec: finger box dimensions.
        grasps_per_batch: grasps handled per vectorised batch at most (fewer for large
            clouds: a batch holds at most :data:`PAIRS_PER_BATCH` grasp-point pairs).
        shifts_m: (S, 2) moves of every grasp along its own x and y axes, metres: the
            result's arrays are then (N, S), one column per moved grasp. A move in the
            grasp's x-y plane keeps the slab |z| <= height/2, so the points are projected
            once for all the moves.
        gripper: whose fingertips place the finger boxes where ``spec.tip_x_m`` is None.
    """
    T = np.asarray(T_world_grasp, dtype=np.float64).reshape(-1, 4, 4)
    n = len(T)
    width = np.broadcast_to(np.asarray(width_m, dtype=np.float64), (n,))
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    shifts = np.zeros((1, 2)) if shifts_m is None else np.asarray(shifts_m, dtype=np.float64).reshape(-1, 2)
    free = np.ones((n, len(shifts)), dtype=bool)
    between = np.zeros((n, len(shifts)), dtype=np.int64)
    if n == 0 or len(points) == 0:
        if shifts_m is None:
            return PointCloudCollision(free[:, 0], between[:, 0])
        return PointCloudCollision(free, between)
    tip = gripper.fingertip_x_m(width) if spec.tip_x_m is None else np.full(n, float(spec.tip_x_m))
    x_fingers = tip - spec.finger_length_m
    x_back = x_fingers - spec.corridor_m
    half_w = 0.5 * width
    y_out = half_w + spec.finger_thickness_m
    half_z = 0.5 * spec.finger_height_m
    batch = max(1, min(grasps_per_batch, PAIRS_PER_BATCH // len(points)))
    for start in range(0, n, batch):
        s = slice(start, min(n, start + batch))
        R = T[s, :3, :3]
        # Grasp-frame coordinate j of point p: p . R[:, j] - t . R[:, j].
        offset = np.einsum("bi,bij->bj", T[s, :3, 3], R)
        # einsum, not a BLAS product: OpenBLAS's threads spin after a call and would take the
        # cores from torch's next GHM pass (measured: GHM 28 -> 110 ms).
        qz = np.einsum("mi,bi->mb", points, R[:, :, 2]) - offset[:, 2]  # (M, batch)
        p, g = np.nonzero(np.abs(qz) <= half_z)
        qx0 = np.einsum("pi,pi->p", points[p], R[g, :, 0]) - offset[g, 0]
        qy0 = np.einsum("pi,pi->p", points[p], R[g, :, 1]) - offset[g, 1]
        g += start
        for k, (dx, dy) in enumerate(shifts):
            qx, abs_y = qx0 - dx, np.abs(qy0 - dy)
            in_x = (qx >= x_fingers[g]) & (qx <= tip[g])
            across = abs_y <= y_out[g]
            wide = abs_y > half_w[g]
            hit = (in_x & wide & across) | ((qx >= x_back[g]) & (qx < x_fingers[g]) & across)
            free[s, k] = np.bincount(g[hit] - start, minlength=s.stop - start) == 0
            between[s, k] = np.bincount(g[in_x & ~wide] - start, minlength=s.stop - start)
    if shifts_m is None:
        return PointCloudCollision(free[:, 0], between[:, 0])
    return PointCloudCollision(free, between)


# ----------------------------------------------------------------- true geometry


class HullCollision(NamedTuple):
    """Result of :func:`gripper_hull_collisions`.

    Attributes:
        colliding_hulls: (N, H) bool, some gripper box intersects hull h.
        colliding_boxes: (N, B) bool, box b intersects some hull or the table.
        hits_table: (N,) bool, some box reaches below the table top.
    """

    colliding_hulls: np.ndarray
    colliding_boxes: np.ndarray
    hits_table: np.ndarray

    @property
    def collision_free(self) -> np.ndarray:
        """(N,) bool, no box touches any hull or the table."""
        return ~(self.colliding_hulls.any(axis=1) | self.hits_table)


def gripper_hull_collisions(
    T_world_grasp: np.ndarray,
    width_m: np.ndarray | float,
    hulls: HullSet | Sequence[np.ndarray],
    table_top_z: float | None = None,
    opening_m: np.ndarray | float | None = None,
    boxes: GripperBoxes | None = None,
    *,
    gripper: GripperModel,
) -> HullCollision:
    """Exact gripper-box vs convex-hull (and table) collisions of N grasps.

    Args:
        T_world_grasp: (N, 4, 4) grasp frames, world.
        width_m: (N,) or scalar grasp widths, metres.
        hulls: a :class:`HullSet`, or hull vertex arrays (V, 3) in the world frame.
        table_top_z: the table top height; boxes reaching below it collide. None: no table.
        opening_m: opening at which to place the gripper geometry (e.g. the full 0.085 m
            for the approach); default the grasp width itself.
        boxes: explicit geometry in the grasp frame ((B, 3) or (N, B, 3) arrays) instead.
        gripper: the gripper whose boxes are placed (where ``boxes`` is None).
    """
    T = np.asarray(T_world_grasp, dtype=np.float64).reshape(-1, 4, 4)
    n = len(T)
    if boxes is None:
        opening = width_m if opening_m is None else opening_m
        boxes = gripper.boxes(np.broadcast_to(np.asarray(opening, dtype=np.float64), (n,)))
    hull_set = hulls if isinstance(hulls, HullSet) else HullSet.from_vertices(hulls)
    n_boxes = boxes.center.shape[-2]
    center = np.broadcast_to(boxes.center, (n, n_boxes, 3))
    half = np.broadcast_to(boxes.half_extent, (n, n_boxes, 3))
    R, t = T[:, :3, :3], T[:, :3, 3]
    center_w = t[:, None, :] + np.einsum("nij,nbj->nbi", R, center)
    hits = np.zeros((n, n_boxes, len(hull_set)), dtype=bool)
    if table_top_z is None:
        table = np.zeros((n, n_boxes), dtype=bool)
    else:
        reach_z = np.einsum("nbi,ni->nb", half, np.abs(R[:, 2, :]))
        table = center_w[..., 2] - reach_z <= table_top_z
    if n and len(hull_set):
        for k, (g, b) in enumerate(_sphere_pairs(center_w, np.linalg.norm(half, axis=-1), hull_set)):
            if len(g):
                hits[g, b, k] = boxes_hit_hull(R[g], center_w[g, b], half[g, b], hull_set.hulls[k])
    return HullCollision(hits.any(axis=1), hits.any(axis=2) | table, table.any(axis=1))


def _sphere_pairs(
    center_w: np.ndarray, radius: np.ndarray, hull_set: HullSet
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per hull, the (grasp, box) index pairs whose bounding spheres meet the hull's.

    A KD-tree over the box centres gathers candidates within a slightly enlarged radius;
    the test ``|c_box - c_hull| <= r_box + r_hull`` then decides each candidate, so the
    pairs are those of the dense (N, B, H) test, in the same row-major order.

    Args:
        center_w: (N, B, 3) box centres, world, metres.
        radius: (N, B) box bounding radii (half diagonals), metres.
        hull_set: the hulls, with their bounding spheres.
    """
    n_boxes = center_w.shape[1]
    flat_center = center_w.reshape(-1, 3)
    flat_radius = radius.reshape(-1)
    reach = (hull_set.radius + flat_radius.max()) * (1.0 + 1e-9) + 1e-12
    near = cKDTree(flat_center).query_ball_point(hull_set.center, reach)
    pairs = []
    for k, candidates in enumerate(near):
        idx = np.sort(np.asarray(candidates, dtype=np.int64))
        gap = np.linalg.norm(flat_center[idx] - hull_set.center[k], axis=-1)
        idx = idx[gap <= flat_radius[idx] + hull_set.radius[k]]
        pairs.append((idx // n_boxes, idx % n_boxes))
    return pairs
