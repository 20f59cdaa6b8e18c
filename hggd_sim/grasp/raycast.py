"""First hits of short line segments on a triangle mesh (the antipodal contact finder).

trimesh's pure-python engine (``trimesh.ray.ray_triangle``) needs ``rtree``, which this
project does not depend on, and tests every triangle in a ray's whole bounding box. Grasp
rays are short (at most the gripper opening), so this caster gathers candidate triangles
with a scipy ``cKDTree`` over triangle centroids, queried at points spaced along each
segment, and runs a vectorised Moller-Trumbore test on the candidates. It is exact: a
triangle is a candidate whenever the segment can touch it (see :meth:`SegmentCaster._pairs`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

_EPS_BARY = 1e-9  # slightly inclusive edges, so a ray cannot slip between two triangles
_CHUNK = 1_000_000  # candidate pairs per vectorised batch


@dataclass(frozen=True)
class SegmentHits:
    """The first hit of each segment.

    Attributes:
        hit: (R,) bool, whether the segment hit the mesh.
        t: (R,) distance along the direction to the hit, metres (inf where none).
        face: (R,) int64 index of the face hit (-1 where none).
        point: (R, 3) hit location, mesh frame (nan where none).
        normal: (R, 3) outward unit face normal at the hit (nan where none).
    """

    hit: np.ndarray
    t: np.ndarray
    face: np.ndarray
    point: np.ndarray
    normal: np.ndarray


class SegmentCaster:
    """Casts segments ``origin + t * direction, t in [min_t, max_t]`` against one mesh.

    Args:
        mesh: the triangle mesh (metres, any frame; hits are reported in that frame).
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        triangles = np.asarray(mesh.triangles, dtype=np.float64)  # (F, 3, 3)
        self.normals = np.asarray(mesh.face_normals, dtype=np.float64)  # (F, 3)
        self._v0 = triangles[:, 0]
        self._e1 = triangles[:, 1] - triangles[:, 0]
        self._e2 = triangles[:, 2] - triangles[:, 0]
        centroid = triangles.mean(axis=1)
        radius = np.linalg.norm(triangles - centroid[:, None, :], axis=-1).max(axis=1)
        n_faces = len(radius)
        # Faces larger than r_cut (a few, e.g. long slivers or a box's 12 faces) are tested
        # against every segment; the rest go through the tree.
        r_cut = float(np.percentile(radius, 95)) if n_faces else 0.0
        r_cut = max(r_cut, float(np.sort(radius)[-min(64, n_faces)])) if n_faces > 64 else r_cut
        self._small = np.flatnonzero(radius <= r_cut) if n_faces > 64 else np.zeros(0, int)
        self._large = np.setdiff1d(np.arange(n_faces), self._small)
        self._r_cut = r_cut
        self._tree = cKDTree(centroid[self._small]) if len(self._small) else None

    def first_hits(
        self,
        origins: np.ndarray,
        directions: np.ndarray,
        max_t: np.ndarray | float,
        min_t: float = 0.0,
    ) -> SegmentHits:
        """The nearest hit with ``min_t <= t <= max_t`` of each segment.

        Args:
            origins: (R, 3) segment starts, metres.
            directions: (R, 3) unit directions.
            max_t: (R,) or scalar segment lengths, metres.
            min_t: hits closer than this are ignored (skip the surface a ray starts on).
        """
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        n_rays = len(origins)
        max_t = np.broadcast_to(np.asarray(max_t, dtype=np.float64), (n_rays,))
        best_t = np.full(n_rays, np.inf)
        best_face = np.full(n_rays, -1, dtype=np.int64)
        ray_idx, face_idx = self._pairs(origins, directions, max_t)
        for start in range(0, len(ray_idx), _CHUNK):
            r = ray_idx[start : start + _CHUNK]
            f = face_idx[start : start + _CHUNK]
            t = _moller_trumbore(origins[r], directions[r], self._v0[f], self._e1[f], self._e2[f])
            ok = (t >= min_t) & (t <= max_t[r])
            r, f, t = r[ok], f[ok], t[ok]
            order = np.lexsort((t, r))
            r, f, t = r[order], f[order], t[order]
            first = np.unique(r, return_index=True)[1]
            r, f, t = r[first], f[first], t[first]
            better = t < best_t[r]
            best_t[r[better]] = t[better]
            best_face[r[better]] = f[better]
        hit = best_face >= 0
        point = np.full((n_rays, 3), np.nan)
        normal = np.full((n_rays, 3), np.nan)
        point[hit] = origins[hit] + best_t[hit, None] * directions[hit]
        normal[hit] = self.normals[best_face[hit]]
        return SegmentHits(hit, best_t, best_face, point, normal)

    def _pairs(
        self, origins: np.ndarray, directions: np.ndarray, max_t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Candidate (ray, face) pairs, each at most once.

        Exactness: samples are spaced ``step`` apart along each segment, so any point h of
        the segment is within step/2 of a sample s; a small face touched at h has its
        centroid c within r_cut of h, so |s - c| <= step/2 + r_cut, the query radius.
        """
        n_rays = len(origins)
        rays: list[np.ndarray] = []
        faces: list[np.ndarray] = []
        if self._tree is not None and n_rays:
            step = max(2.0 * self._r_cut, 1e-6)
            n_samples = np.ceil(max_t / step).astype(np.int64) + 1
            sample_ray = np.repeat(np.arange(n_rays), n_samples)
            offsets = np.arange(len(sample_ray)) - np.repeat(np.cumsum(n_samples) - n_samples, n_samples)
            frac = offsets / np.maximum(n_samples[sample_ray] - 1, 1)
            samples = origins[sample_ray] + (frac * max_t[sample_ray])[:, None] * directions[sample_ray]
            near = cKDTree(samples).sparse_distance_matrix(
                self._tree, 0.5 * step + self._r_cut, output_type="ndarray"
            )
            key = np.unique(sample_ray[near["i"]] * len(self._small) + near["j"])
            rays.append(key // len(self._small))
            faces.append(self._small[key % len(self._small)])
        if len(self._large) and n_rays:
            rays.append(np.repeat(np.arange(n_rays), len(self._large)))
            faces.append(np.tile(self._large, n_rays))
        if not rays:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return np.concatenate(rays), np.concatenate(faces)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (P, 3) arrays (faster than np.cross for many rows)."""
    return np.stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ],
        axis=1,
    )


def _moller_trumbore(
    origin: np.ndarray, direction: np.ndarray, v0: np.ndarray, e1: np.ndarray, e2: np.ndarray
) -> np.ndarray:
    """(P,) ray parameter of each (ray, triangle) pair's intersection, nan where none.

    Args:
        origin, direction: (P, 3) rays; v0: (P, 3) first vertices; e1, e2: (P, 3) edges
            v1 - v0 and v2 - v0.
    """
    pvec = _cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        tvec = origin - v0
        u = np.einsum("ij,ij->i", tvec, pvec) * inv
        qvec = _cross(tvec, e1)
        v = np.einsum("ij,ij->i", direction, qvec) * inv
        t = np.einsum("ij,ij->i", e2, qvec) * inv
        ok = (np.abs(det) > 1e-15) & (u >= -_EPS_BARY) & (v >= -_EPS_BARY) & (u + v <= 1.0 + _EPS_BARY)
    return np.where(ok, t, np.nan)
