"""Convex decomposition with CoACD, cached on disk by (mesh content hash, parameters).

Cache entries are ``<root>/<hash[:16]>-<params_key>.npz`` holding the hull vertices
(``hull_00``, ``hull_01``, ...: (V_k, 3) float32, object frame, metres). Lookups read the
user cache first and then the decompositions committed under ``assets/``; writes go to
the user cache (or an explicit root). Because the key covers the content and every
parameter, a stale entry is never used.
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from hggd_sim.atomic import atomic_savez
from hggd_sim.errors import HggdSimError, MeshError
from hggd_sim.objects.prepare import PreparedMesh, prepare_source
from hggd_sim.objects.source import ObjectSource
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


#: The defaults until 2026-12-15 (their hulls bulged up to 10 mm beyond the meshes): what
#: datasets that do not record their hulls were made with, and the benchmark's "before".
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


def run_coacd(mesh: PreparedMesh, params: DecompositionParams) -> list[np.ndarray]:
    """Decompose with CoACD (slow: seconds to a minute per object). Returns hull vertices."""
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(mesh.vertices, mesh.faces),
        threshold=params.threshold,
        max_convex_hull=params.max_convex_hull,
        mcts_iterations=params.mcts_iterations,
        preprocess_resolution=params.preprocess_resolution,
        decimate=params.decimate,
        max_ch_vertex=params.max_ch_vertex,
        seed=params.seed,
        preprocess_mode=params.preprocess_mode,
    )
    hulls = solid_hulls([np.asarray(v, dtype=np.float64) for v, _ in parts if len(v) >= 4])
    if not hulls:
        raise MeshError(mesh.name, "CoACD returned no convex part")
    return hulls


def store(mesh: PreparedMesh, params: DecompositionParams, hulls: list[np.ndarray], root: Path) -> Path:
    """Write an entry atomically."""
    hull_arrays = {f"hull_{k:02d}": h.astype(np.float32) for k, h in enumerate(hulls)}
    return atomic_savez(root / _entry_name(mesh, params), **hull_arrays)


def decompose(
    mesh: PreparedMesh, params: DecompositionParams, cache_dir: Path | None = None
) -> list[np.ndarray]:
    """Hulls from the cache, or from CoACD (then stored in ``cache_dir`` or the user cache).

    Cached hulls pass :func:`solid_hulls` too, so an entry written before flat hulls were
    thickened still builds a scene."""
    root = Path(cache_dir) if cache_dir is not None else cache_root() / "decompositions"
    roots = [root] if cache_dir is not None else None
    hulls = lookup(mesh, params, roots)
    if hulls is None:  # run_coacd returns solid hulls already
        hulls = run_coacd(mesh, params)
        store(mesh, params, hulls, root)
        return _read(root / _entry_name(mesh, params)) or hulls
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


def _build_one(source: ObjectSource, params: DecompositionParams, root: Path) -> tuple[str, int, bool]:
    mesh = prepare_source(source)
    cached = lookup(mesh, params, [root, BUNDLED_DECOMPOSITIONS])
    if cached is not None:
        return source.name, len(cached), False
    hulls = run_coacd(mesh, params)
    store(mesh, params, hulls, root)
    return source.name, len(hulls), True


@dataclass(frozen=True)
class BuildReport:
    built: list[str]
    cached: list[str]
    failed: dict[str, str]


def build_cache(
    sources: Sequence[ObjectSource],
    params: DecompositionParams,
    cache_dir: Path | None = None,
    workers: int = 2,
    progress: bool = True,
) -> BuildReport:
    """Decompose every source not yet cached, in parallel, with a progress bar.

    A bad mesh is reported in ``failed`` with its error and never stops the batch.
    """
    from tqdm import tqdm

    root = Path(cache_dir) if cache_dir is not None else cache_root() / "decompositions"
    built, cached, failed = [], [], {}
    bar = tqdm(total=len(sources), desc="decomposing", unit="obj", disable=not progress)

    def record(source: ObjectSource, outcome) -> None:
        try:
            _, _, fresh = outcome()
            (built if fresh else cached).append(source.name)
        except HggdSimError as exc:
            failed[source.name] = str(exc)
            log.warning("skipping %s: %s", source.label, exc)
        bar.update(1)

    if workers <= 1:
        for s in sources:
            record(s, lambda s=s: _build_one(s, params, root))
    else:
        # CoACD's OpenMP threads do not survive a fork: start workers fresh.
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = {pool.submit(_build_one, s, params, root): s for s in sources}
            for future in as_completed(futures):
                record(futures[future], future.result)
    bar.close()
    return BuildReport(sorted(built), sorted(cached), dict(sorted(failed.items())))
