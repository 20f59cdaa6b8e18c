"""Convex decomposition with CoACD, cached on disk by (mesh content hash, parameters).

Cache entries are ``<root>/<hash[:16]>-<params_key>.npz`` holding the hull vertices
(``hull_00``, ``hull_01``, ...: (V_k, 3) float32, object frame, metres). Lookups read the
user cache first and then the decompositions committed under ``assets/``; writes go to
the user cache (or an explicit root). Because the key covers the content and every
parameter, a stale entry is never used.

CoACD runs in a child process (:mod:`hggd_sim.objects.coacd_process`), so a mesh on which
it crashes or hangs fails alone. Such a failure is remembered beside the hull entries, in
``<hash[:16]>-<params_key>.failed.json`` (:func:`remember_failure`), so that a resumed run
skips the mesh at once; other parameters, a newer CoACD or, after a timeout, a longer limit
try it afresh. A cache hit never starts a child.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from hggd_sim.atomic import atomic_savez, atomic_write_json
from hggd_sim.errors import HggdSimError, MeshError
from hggd_sim.objects import coacd_process
from hggd_sim.objects.coacd_process import DEFAULT_TIMEOUT_S, DecompositionFailed, Failure, coacd_version
from hggd_sim.objects.prepare import PreparedMesh
from hggd_sim.paths import BUNDLED_DECOMPOSITIONS, cache_root

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DecompositionParams:
    """CoACD settings (see the CoACD paper and ``coacd.run_coacd``).

    The hulls are what the simulation collides with, while the camera renders the mesh, so
    they must not bulge beyond it. With the earlier defaults (threshold 0.08, at most 16
    hulls, CoACD's manifold preprocessing on the meshes that are not watertight) the large
    cup's 80 mm foot ring was 83-84 mm across in its hulls, its body up to 6.7 mm too wide,
    and the clamps' hulls stood up to 10 mm outside their meshes. The preprocessing remeshes
    at 1/50 of the object's size (2 mm here), and the 16-hull cap merges parts into cones.
    These defaults (threshold 0.04, up to 32 hulls, no preprocessing) keep the hull surface
    within 3.9 mm of the mesh on the cups, with the foot ring exact, and 6.7 mm on the clamps
    (``experiments/bench_decomposition.py``). Each hull is decimated to at most 32
    vertices, which keeps contacts fast.

    ``preprocess_mode`` is CoACD's: "off" decomposes the cleaned mesh as it is, "auto" or
    "on" remesh it first (a manifold that CoACD can always cut, but a coarser one).
    """

    threshold: float = 0.04
    max_convex_hull: int = 32
    mcts_iterations: int = 60
    preprocess_resolution: int = 50
    decimate: bool = True
    max_ch_vertex: int = 32
    seed: int = 0
    preprocess_mode: Literal["off", "auto", "on"] = "off"

    def key(self) -> str:
        fields = asdict(self)
        if fields["preprocess_mode"] == "auto":
            # The mode before this field existed: entries written then keep their key.
            del fields["preprocess_mode"]
        blob = json.dumps(fields, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:10]


#: The earlier defaults, whose hulls stand up to 10 mm beyond the meshes: what datasets that
#: do not record their hulls were made with, and the decomposition benchmark's "before".
EARLIER_DEFAULTS = DecompositionParams(threshold=0.08, max_convex_hull=16, preprocess_mode="auto")


def _entry_name(mesh: PreparedMesh, params: DecompositionParams) -> str:
    return f"{mesh.content_hash[:16]}-{params.key()}.npz"


def _read(path: Path) -> list[np.ndarray] | None:
    try:
        with np.load(path) as data:
            hulls = [data[k].astype(np.float64) for k in sorted(data.files) if k.startswith("hull_")]
    except Exception as exc:  # a truncated or foreign file is a cache miss, never a crash
        log.warning("ignoring unreadable cache entry %s (%s)", path, exc)
        return None
    return hulls or None


def lookup(
    mesh: PreparedMesh, params: DecompositionParams, roots: Sequence[Path] | None = None
) -> list[np.ndarray] | None:
    """Cached hulls for ``mesh``, or None."""
    name = _entry_name(mesh, params)
    for root in roots if roots is not None else (cache_root() / "decompositions", BUNDLED_DECOMPOSITIONS):
        path = Path(root) / name
        if path.is_file():
            hulls = _read(path)
            if hulls is not None:
                return hulls
    return None


#: A hull thinner than this (its smallest principal extent) is flat: Qhull cannot span it
#: and MuJoCo gives it no volume. (Thin but real slivers, e.g. 2 um in 065-g_cups, stay.)
FLAT_M = 1e-7
#: A flat hull is given this thickness, centred on its plane.
FLAT_THICKNESS_M = 0.002


def solid_hull(points: np.ndarray) -> np.ndarray | None:
    """The hull's points, a flat one (a disc CoACD may return for a thin floor) made a slab of
    FLAT_THICKNESS_M about its plane; None for a hull thinner than a plane (a line or point),
    which has no collision volume to keep."""
    centred = points - points.mean(axis=0)
    axes = np.linalg.svd(centred, full_matrices=False)[2]
    extent = np.abs(centred @ axes.T).max(axis=0)
    if len(points) < 3 or extent[1] < FLAT_M:
        return None
    if extent[2] >= FLAT_M:
        return points
    offset = 0.5 * FLAT_THICKNESS_M * axes[2]
    return np.vstack([points + offset, points - offset])


def solid_hulls(hulls: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Every hull as a solid (see :func:`solid_hull`); degenerate ones dropped."""
    return [h for h in (solid_hull(p) for p in hulls) if h is not None]


def run_coacd(
    mesh: PreparedMesh,
    params: DecompositionParams,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    worker: str | None = None,
) -> list[np.ndarray]:
    """Decompose with CoACD in a child process (slow: seconds to minutes per object).

    Returns the solid hulls (:func:`solid_hulls`), (V_k, 3) float64 each. Raises
    DecompositionFailed if the child crashes, runs past ``timeout_s`` seconds or CoACD
    yields no usable part. ``worker`` is the ``"module:function"`` the child runs, by default
    ``coacd_process.COACD_WORKER`` (read at call time).
    """
    kwargs = {
        "threshold": params.threshold,
        "max_convex_hull": params.max_convex_hull,
        "mcts_iterations": params.mcts_iterations,
        "preprocess_resolution": params.preprocess_resolution,
        "decimate": params.decimate,
        "max_ch_vertex": params.max_ch_vertex,
        "seed": params.seed,
        "preprocess_mode": params.preprocess_mode,
    }
    worker = worker or coacd_process.COACD_WORKER
    parts = coacd_process.run_isolated(mesh.vertices, mesh.faces, mesh.name, kwargs, timeout_s, worker)
    hulls = solid_hulls(parts)
    if not hulls:
        failure = Failure("error", "CoACD returned no convex part", timeout_s, None, coacd_version())
        raise DecompositionFailed(mesh.name, failure)
    return hulls


def store(mesh: PreparedMesh, params: DecompositionParams, hulls: list[np.ndarray], root: Path) -> Path:
    """Write an entry atomically."""
    hull_arrays = {f"hull_{k:02d}": h.astype(np.float32) for k, h in enumerate(hulls)}
    return atomic_savez(root / _entry_name(mesh, params), **hull_arrays)


#: The suffix of a failure marker, which replaces the ``.npz`` of its mesh's hull entry.
FAILURE_SUFFIX = ".failed.json"


def _marker_name(mesh: PreparedMesh, params: DecompositionParams) -> str:
    return _entry_name(mesh, params).removesuffix(".npz") + FAILURE_SUFFIX


def remember_failure(mesh: PreparedMesh, params: DecompositionParams, failure: Failure, root: Path) -> Path:
    """Write the failure marker of (mesh, params) atomically; its path."""
    payload = {
        "mesh": mesh.name,
        "set": mesh.set_name,
        "content_hash": mesh.content_hash,
        "params": asdict(params),
        **failure.to_json(),
    }
    return atomic_write_json(Path(root) / _marker_name(mesh, params), payload)


def remembered_failure(
    mesh: PreparedMesh, params: DecompositionParams, roots: Sequence[Path] | None = None
) -> tuple[Path, Failure] | None:
    """The marker of an earlier failure of (mesh, params) in ``roots``, and its failure; None if
    there is none. A marker that is unreadable or written for another mesh is ignored."""
    name = _marker_name(mesh, params)
    for root in roots if roots is not None else _default_roots():
        path = Path(root) / name
        if not path.is_file():
            continue
        try:
            payload = json.loads(path.read_text())
            failure = Failure.from_json(payload, str(path))
        except (OSError, ValueError, HggdSimError) as exc:
            log.warning("ignoring unreadable failure marker %s (%s)", path, exc)
            continue
        if payload.get("content_hash") == mesh.content_hash and payload.get("params") == asdict(params):
            return path, failure
    return None


def _default_roots() -> tuple[Path, Path]:
    return cache_root() / "decompositions", BUNDLED_DECOMPOSITIONS


def cached_or_decomposed(
    mesh: PreparedMesh,
    params: DecompositionParams,
    root: Path,
    roots: Sequence[Path] | None,
    timeout_s: float,
    worker: str | None,
) -> tuple[list[np.ndarray], bool]:
    """The hulls of ``mesh`` from ``roots`` (default: user cache, then the committed ones) or
    from CoACD, stored in ``root``; and whether CoACD ran. A remembered failure that still
    holds is raised without starting a child; a new one is remembered in ``root``."""
    hulls = lookup(mesh, params, roots)
    if hulls is not None:
        return hulls, False
    remembered = remembered_failure(mesh, params, roots)
    if remembered is not None and remembered[1].holds_for(timeout_s):
        raise DecompositionFailed(mesh.name, remembered[1], remembered[0])
    try:
        hulls = run_coacd(mesh, params, timeout_s, worker)
    except DecompositionFailed as exc:
        marker = remember_failure(mesh, params, exc.failure, root)
        raise DecompositionFailed(mesh.name, exc.failure, marker) from None
    store(mesh, params, hulls, root)
    (root / _marker_name(mesh, params)).unlink(missing_ok=True)
    return _read(root / _entry_name(mesh, params)) or hulls, True


def decompose(
    mesh: PreparedMesh,
    params: DecompositionParams,
    cache_dir: Path | None = None,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    worker: str | None = None,
) -> list[np.ndarray]:
    """Hulls from the cache, or from CoACD in a child process (then stored in ``cache_dir`` or
    the user cache), (V_k, 3) float64 each.

    Raises DecompositionFailed (a MeshError, which a batch skips) when CoACD crashes, runs
    past ``timeout_s`` seconds or fails, now or in an earlier call that left a marker.
    Cached hulls pass :func:`solid_hulls` too, so an entry written before flat hulls were
    thickened still builds a scene."""
    root = Path(cache_dir) if cache_dir is not None else cache_root() / "decompositions"
    roots = [root] if cache_dir is not None else None
    hulls, _ = cached_or_decomposed(mesh, params, root, roots, timeout_s, worker)
    hulls = solid_hulls(hulls)
    if not hulls:
        raise MeshError(mesh.name, "every cached convex part is degenerate (flat or a line)")
    return hulls


def hull_excess_m(
    mesh: PreparedMesh, hulls: Sequence[np.ndarray], samples: int = 200_000, seed: int = 0
) -> np.ndarray:
    """How far the hulls' outer surface stands outside the mesh, at points spread evenly
    over it (metres, 0 where a point lies on or inside the mesh).

    Points on a hull face that lie inside another hull are not on the collision surface and
    are left out. Each point is measured to the nearest of ``samples`` points on the mesh
    surface, signed by that face's outward normal, so the figures are good to about the
    sample spacing (0.5 mm for a 10 cm object at the default).

    Args:
        mesh: the prepared mesh (object frame).
        hulls: its convex parts, (V_k, 3) in the same frame.
        samples: points on the mesh surface; as many again are spread over the hulls.
        seed: seed of both samplings.
    """
    import trimesh
    from scipy.spatial import cKDTree

    surface = mesh.trimesh()
    ref, faces = trimesh.sample.sample_surface_even(surface, samples, seed=seed)
    normals = surface.face_normals[faces]
    points, _ = _outer_hull_points(hulls, samples, seed)
    dist, nearest = cKDTree(ref).query(points)
    outside = np.einsum("ij,ij->i", points - ref[nearest], normals[nearest]) > 0
    return np.where(outside, dist, 0.0)


def mesh_outside_hulls_m(
    mesh: PreparedMesh, hulls: Sequence[np.ndarray], samples: int = 200_000, seed: int = 0
) -> np.ndarray:
    """The other direction of :func:`hull_excess_m`: how far the mesh surface stands outside
    every hull, at points spread evenly over it (metres, 0 where a point lies in some hull).

    Where it is positive the object is smaller in the physics than the camera shows it (CoACD
    caps each hull's vertices, so a round object's few hulls cut inside its mesh). Each
    point outside all hulls is measured to the nearest of ``samples`` points on the hulls'
    outer surface, so the figures are good to about the sample spacing.
    """
    import trimesh
    from scipy.spatial import cKDTree

    ref, _ = trimesh.sample.sample_surface_even(mesh.trimesh(), samples, seed=seed)
    points, parts = _outer_hull_points(hulls, samples, seed)
    inside = np.zeros(len(ref), dtype=bool)
    for c in parts:
        inside |= (ref @ c.equations[:, :3].T + c.equations[:, 3] <= 1e-6).all(axis=1)
    dist, _ = cKDTree(points).query(ref)
    return np.where(inside, 0.0, dist)


def _outer_hull_points(hulls: Sequence[np.ndarray], samples: int, seed: int):
    """About ``samples`` points spread over the hulls' faces by area, less those inside
    another hull (not on the collision surface); also the hulls (scipy ``ConvexHull``)."""
    import trimesh
    from scipy.spatial import ConvexHull

    parts = [ConvexHull(h) for h in hulls]
    area = np.array([c.area for c in parts])
    counts = np.maximum(1, np.round(samples * area / area.sum()).astype(int))
    outer = []
    for k, (c, n) in enumerate(zip(parts, counts, strict=True)):
        hull = trimesh.Trimesh(c.points, c.simplices)
        points, _ = trimesh.sample.sample_surface(hull, int(n), seed=seed + k)
        inside = np.zeros(len(points), dtype=bool)
        for j, other in enumerate(parts):
            if j != k:
                eq = other.equations
                inside |= (points @ eq[:, :3].T + eq[:, 3] < -1e-6).all(axis=1)
        outer.append(points[~inside])
    return np.concatenate(outer), parts
