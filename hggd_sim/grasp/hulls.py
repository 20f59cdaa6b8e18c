"""Convex hulls prepared for exact, vectorised box-vs-hull intersection tests.

:func:`boxes_hit_hull` decides, for many oriented boxes at once, whether each touches one
convex hull. It is exact, in three stages:

1. Separating axes: 32 fixed world directions (plus, for big hulls, the face normals of
   the inscribed hull below; the extents along them are the hull's own, precomputed), the
   3 box axes and the hull's face normals. Projections disjoint on any axis prove the pair
   disjoint (most pairs end here).
2. Containment: a hull vertex inside the box, or a box corner inside the hull, proves
   contact.
3. Edges: two convex polytopes meet iff one holds a vertex of the other or an edge of one
   meets the other (a vertex of their intersection lies on three facet planes: all of one
   body, a vertex of it; otherwise two of one body, an edge of it). So the pairs left are
   decided by clipping the hull's edges against the box (slabs) and the box's 12 edges
   against the hull's face planes (Cyrus-Beck). qhull's in-plane diagonals lie inside the
   hull, so listing them as edges changes nothing.

Big hulls (raw decompositions reach 3,000 vertices) also keep an inscribed hull of 64 of
their vertices (farthest-point sampled): a box that meets the inscribed hull meets the hull,
so most colliding boxes are settled on the small one. Touching counts as meeting.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import fpsample
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from hggd_sim.errors import MeshError

_WORK = 2_000_000  # array elements per vectorised batch, to bound memory
_FIRST_AXES_STRIDE = 4  # _not_separated tries every 4th axis first
_INNER_VERTICES = 64  # hulls with more vertices get an inscribed hull of this many
_SIGNS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
#: The 12 edges of a box, as index pairs into the corner order of ``_SIGNS``.
_BOX_EDGES = np.array([[a, b] for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1])


def _half_sphere_directions(n: int) -> np.ndarray:
    """(n, 3) unit directions spread over a half sphere (Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = i / n
    phi = np.pi * (1.0 + 5.0**0.5) * i
    rho = np.sqrt(1.0 - z**2)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)


#: Fixed candidate axes; with their negatives they cover the sphere about every 20 degrees.
_DOP_DIRECTIONS = _half_sphere_directions(32)


@dataclass(frozen=True)
class ConvexHullData:
    """One convex hull, prepared.

    Attributes:
        vertices: (V, 3) hull vertices, metres.
        normals: (F, 3) distinct outward unit face normals.
        face_lo, face_hi: (F,) min and max of n . v over the hull (face_hi: the face plane).
        edges: (E, 2) int, vertex index pairs of the triangulation's edges.
        dop_axes: (K, 3) cheap candidate axes tried first: 32 fixed directions, plus the
            inscribed hull's face normals for big hulls.
        dop_lo, dop_hi: (K,) this hull's extents along them.
        inner: an inscribed hull of some of the vertices, for hulls with many vertices.
    """

    vertices: np.ndarray
    normals: np.ndarray
    face_lo: np.ndarray
    face_hi: np.ndarray
    edges: np.ndarray
    dop_axes: np.ndarray
    dop_lo: np.ndarray
    dop_hi: np.ndarray
    inner: ConvexHullData | None

    @staticmethod
    def from_points(points: np.ndarray, name: str = "hull") -> ConvexHullData:
        """The convex hull of (V >= 4, 3) points; raises MeshError naming ``name``."""
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4:
            raise MeshError(name, f"needs (V >= 4, 3) vertices, got {points.shape}")
        try:
            hull = ConvexHull(points)
        except QhullError:
            try:  # flat or nearly flat: joggle
                hull = ConvexHull(points, qhull_options="QJ")
            except QhullError as exc:
                raise MeshError(name, f"qhull failed: {exc}") from exc
        verts = points[hull.vertices]
        eq = np.unique(np.round(hull.equations, 12), axis=0)
        normals = eq[:, :3] / np.linalg.norm(eq[:, :3], axis=1, keepdims=True)
        proj = verts @ normals.T
        remap = np.full(len(points), -1, dtype=np.int64)
        remap[hull.vertices] = np.arange(len(hull.vertices))
        a = remap[hull.simplices.ravel()]
        b = remap[hull.simplices[:, [1, 2, 0]].ravel()]
        edges = np.unique(np.sort(np.stack([a, b], axis=1), axis=1), axis=0)
        inner = None
        dop_axes = _DOP_DIRECTIONS
        if len(verts) > 2 * _INNER_VERTICES:
            keep = fpsample.fps_sampling(verts, _INNER_VERTICES, start_idx=0)
            try:
                inner = ConvexHullData.from_points(verts[np.sort(keep)], name)
                dop_axes = np.vstack([_DOP_DIRECTIONS, inner.normals])
            except MeshError:
                inner = None
        dop = verts @ dop_axes.T
        return ConvexHullData(
            verts, normals, proj.min(0), proj.max(0), edges, dop_axes, dop.min(0), dop.max(0), inner
        )


@dataclass(frozen=True)
class HullSet:
    """H prepared convex hulls, with bounding spheres for the broad phase.

    Attributes:
        hulls: the H prepared hulls.
        center: (H, 3) bounding-sphere centres, metres; radius: (H,) their radii.
    """

    hulls: tuple[ConvexHullData, ...]
    center: np.ndarray
    radius: np.ndarray

    def __len__(self) -> int:
        return len(self.hulls)

    @staticmethod
    def from_vertices(hulls: Sequence[np.ndarray]) -> HullSet:
        """Prepare hulls given as point sets (each (V, 3); their convex hull is used)."""
        data = tuple(ConvexHullData.from_points(v, f"hull {i}") for i, v in enumerate(hulls))
        center = np.array([0.5 * (d.vertices.min(0) + d.vertices.max(0)) for d in data])
        radius = np.array(
            [np.linalg.norm(d.vertices - c, axis=1).max() for d, c in zip(data, center, strict=True)]
        )
        return HullSet(data, center.reshape(-1, 3), radius.reshape(-1))


def boxes_hit_hull(R: np.ndarray, center_w: np.ndarray, half: np.ndarray, hull: ConvexHullData) -> np.ndarray:
    """(P,) bool, whether each oriented box touches the hull (exact, see module docstring).

    Args:
        R: (P, 3, 3) box axes as columns (world).
        center_w: (P, 3) box centres, world, metres.
        half: (P, 3) half sizes along the box axes, metres.
        hull: the prepared hull (world frame).
    """
    hit = np.zeros(len(R), dtype=bool)
    todo = np.arange(len(R))
    if hull.inner is not None:
        hit = boxes_hit_hull(R, center_w, half, hull.inner)
        todo = np.flatnonzero(~hit)
    n_work = max(3 * len(hull.vertices), 3 * len(hull.edges), 12 * len(hull.normals), 24)
    per_batch = max(1, _WORK // n_work)
    for start in range(0, len(todo), per_batch):
        idx = todo[start : start + per_batch]
        hit[idx] = _boxes_hit_hull(R[idx], center_w[idx], half[idx], hull)
    return hit


def _in_box_frames(X: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(P, K, 3) directions X (K, 3) in each box frame R (P, 3, 3), as one matrix product."""
    n_box = len(R)
    stacked = X @ R.transpose(1, 0, 2).reshape(3, 3 * n_box)  # (K, 3P)
    return stacked.reshape(len(X), n_box, 3).transpose(1, 0, 2)


def _boxes_hit_hull(R, cw, h, hull: ConvexHullData) -> np.ndarray:
    # Separating axes. A box's support along a unit axis n is sum_i h_i |a_i . n|.
    live = _not_separated(R, cw, h, hull.dop_axes, hull.dop_lo, hull.dop_hi)
    idx = np.flatnonzero(live)  # box axes: the hull's bounds in each box's centred frame
    v_box = _in_box_frames(hull.vertices, R[idx]) - np.einsum("pj,pji->pi", cw[idx], R[idx])[:, None]
    keep = ~np.any((v_box.min(axis=1) > h[idx]) | (v_box.max(axis=1) < -h[idx]), axis=1)
    idx, v_box = idx[keep], v_box[keep]
    keep = _not_separated(R[idx], cw[idx], h[idx], hull.normals, hull.face_lo, hull.face_hi)
    idx, v_box = idx[keep], v_box[keep]
    # Containment: a hull vertex in the box, or a box corner in the hull.
    inside = np.all(np.abs(v_box) <= h[idx, None, :], axis=-1).any(axis=1)
    corners = cw[idx, None, :] + np.einsum("pij,pcj->pci", R[idx], _SIGNS * h[idx, None, :])
    rest = np.flatnonzero(~inside)
    inside[rest] = np.all(corners[rest] @ hull.normals.T <= hull.face_hi, axis=-1).any(axis=1)
    hit = np.zeros(len(R), dtype=bool)
    hit[idx[inside]] = True
    unsure = ~inside
    if unsure.any():
        hit[idx[unsure]] = _edges_meet(v_box[unsure], h[idx[unsure]], corners[unsure], hull)
    return hit


def _not_separated(R, cw, h, axes, lo, hi) -> np.ndarray:
    """(P,) bool, no axis of ``axes`` (K, 3) separates box p from the extents [lo, hi] (K,).

    Every ``_FIRST_AXES_STRIDE``-th axis is tried on all boxes first (an even spread, which
    separates most), the others on the boxes left.
    """
    live = np.ones(len(R), dtype=bool)
    first = np.zeros(len(axes), dtype=bool)
    first[::_FIRST_AXES_STRIDE] = True
    for pick in (first, ~first):
        idx = np.flatnonzero(live)
        if not len(idx) or not pick.any():
            continue
        ax = axes[pick]
        proj_c = cw[idx] @ ax.T
        r = np.einsum("pki,pi->pk", np.abs(_in_box_frames(ax, R[idx])), h[idx])
        live[idx] = ~np.any((proj_c - r > hi[pick]) | (proj_c + r < lo[pick]), axis=1)
    return live


def _edges_meet(v_box, h, corners_w, hull: ConvexHullData) -> np.ndarray:
    """(P,) bool, a hull edge meets box p, or an edge of box p meets the hull.

    Args:
        v_box: (P, V, 3) hull vertices in each box's centred frame.
        h: (P, 3) box half sizes.
        corners_w: (P, 8, 3) box corners, world.
    """
    p0 = v_box[:, hull.edges[:, 0]]  # (P, E, 3)
    d = v_box[:, hull.edges[:, 1]] - p0
    out = _segments_meet_box(p0, d, h[:, None, :]).any(axis=1)
    todo = np.flatnonzero(~out)
    if len(todo):
        q0 = corners_w[todo][:, _BOX_EDGES[:, 0]]  # (P, 12, 3)
        dq = corners_w[todo][:, _BOX_EDGES[:, 1]] - q0
        # n . (q0 + s dq) <= hi for every face  <=>  s den <= num.
        num = hull.face_hi - q0 @ hull.normals.T  # (P, 12, F)
        den = dq @ hull.normals.T
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = num / den
        s_lo = np.max(np.where(den < 0, ratio, 0.0), axis=-1)
        s_hi = np.min(np.where(den > 0, ratio, 1.0), axis=-1)
        parallel_out = np.any((den == 0) & (num < 0), axis=-1)
        out[todo] = np.any((s_lo <= s_hi) & ~parallel_out, axis=1)
    return out


def _segments_meet_box(p0: np.ndarray, d: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(...,) bool, segments p0 + s d (s in [0, 1]) meet the box |x_i| <= half_i (slabs)."""
    flat = d == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        s_a = (-half - p0) / d
        s_b = (half - p0) / d
    s_in = np.where(flat, -np.inf, np.minimum(s_a, s_b)).max(axis=-1)
    s_out = np.where(flat, np.inf, np.maximum(s_a, s_b)).min(axis=-1)
    outside_flat = np.any(flat & (np.abs(p0) > half), axis=-1)
    return (np.maximum(s_in, 0.0) <= np.minimum(s_out, 1.0)) & ~outside_flat
