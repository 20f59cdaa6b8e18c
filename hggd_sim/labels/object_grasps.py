"""Dense object-level antipodal grasps, cached on disk per object.

Each object's grasps come from :func:`hggd_sim.grasp.mesh_antipodal.sample_antipodal_grasps`
in the object's own frame (collision-free against its own hulls, at the grasp width and
fully open), scored by the force-closure quality ``clip(1.1 - mu_min, 0, 1)``, best first.
The sampler is seeded from ``SeedSequence([sample_seed, <mesh hash>])``, so the result is
a function of (mesh, hulls, config, seed) alone and a cache hit equals a miss.

Cache entries live under ``<cache_root()>/object_grasps/`` (or an explicit folder), named
``<mesh hash[:16]>-<key>.npz`` where ``key`` hashes the hulls, every sampling parameter, the
seed and the gripper geometry (:attr:`~hggd_sim.grasp.gripper.GripperModel.digest`), so a stale
entry is never used. An entry holds

* ``T_object_grasp``: (N, 4, 4) float32, grasp frames in the object frame, metres
  (re-orthonormalised in float64 when read);
* ``width_m``: (N,) float32; ``score``: (N,) float32; ``mu_min``: (N,) float32.

Writes are atomic (temporary file, then rename); an unreadable entry is a cache miss. A
process-wide memory cache sits in front of the disk (what is returned is always what the
disk holds, so first and later calls agree bit for bit).
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hggd_sim.atomic import atomic_savez
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.hulls import HullSet
from hggd_sim.grasp.mesh_antipodal import SAMPLER_VERSION, AntipodalConfig, sample_antipodal_grasps
from hggd_sim.objects.prepare import grid_units, snap_to_grid
from hggd_sim.paths import cache_root

if TYPE_CHECKING:
    from hggd_sim.objects.library import SimObject

log = logging.getLogger(__name__)

#: Object-frame grasps per cache entry name; process-wide.
_MEMORY: dict[str, Grasps] = {}
_MEMORY_LIMIT = 512


def hulls_digest(obj: SimObject) -> str:
    """sha256 of the object's hull vertices, in order, in units of the mesh grid (int64,
    :data:`hggd_sim.objects.prepare.GRID_M`): last-bit differences between CPUs (a flat
    hull is thickened along an SVD axis) leave it unchanged."""
    h = hashlib.sha256()
    for hull in obj.hulls:
        h.update(np.ascontiguousarray(grid_units(snap_to_grid(hull))).tobytes())
        h.update(b"|")
    return h.hexdigest()


def entry_name(obj: SimObject, config: AntipodalConfig, sample_seed: int, gripper: GripperModel) -> str:
    """The cache file name of one object's grasps: content hash, every parameter, the
    sampler's version and the gripper's digest."""
    key = {
        "hulls": hulls_digest(obj),
        "config": asdict(config),
        "seed": int(sample_seed),
        "sampler": SAMPLER_VERSION,
        "gripper": gripper.digest,
    }
    blob = json.dumps(key, sort_keys=True).encode()
    return f"{obj.mesh.content_hash[:16]}-{hashlib.sha256(blob).hexdigest()[:12]}.npz"


def default_cache_dir() -> Path:
    return cache_root() / "object_grasps"


def sample_object_grasps(
    obj: SimObject, config: AntipodalConfig, gripper: GripperModel, rng: np.random.Generator
) -> tuple[Grasps, np.ndarray]:
    """Uncached sampling for ``gripper``: (grasps in the object frame best first, mu_min (N,))."""
    hulls = HullSet.from_vertices(obj.hulls)
    found = sample_antipodal_grasps(obj.mesh.trimesh(), hulls, rng, config, gripper=gripper)
    return found.grasps, found.mu_min


def _read(path: Path) -> Grasps | None:
    try:
        with np.load(path) as data:
            T = data["T_object_grasp"].astype(np.float64)
            width = data["width_m"].astype(np.float64)
            score = data["score"].astype(np.float64)
        return Grasps(_orthonormalised(T.reshape(-1, 4, 4)), width, score)
    except Exception as exc:  # a truncated or foreign file is a miss, never a crash
        log.warning("ignoring unreadable object-grasp entry %s (%s)", path, exc)
        return None


def _orthonormalised(T: np.ndarray) -> np.ndarray:
    """(N, 4, 4) with exact rotations again (Gram-Schmidt on x, y) after float32 storage."""
    x = T[:, :3, 0] / np.linalg.norm(T[:, :3, 0], axis=1, keepdims=True)
    y = T[:, :3, 1] - np.einsum("ij,ij->i", T[:, :3, 1], x)[:, None] * x
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    out = T.copy()
    out[:, :3, 0], out[:, :3, 1], out[:, :3, 2] = x, y, np.cross(x, y)
    out[:, 3] = (0.0, 0.0, 0.0, 1.0)
    return out


def _store(path: Path, grasps: Grasps, mu_min: np.ndarray) -> None:
    atomic_savez(
        path,
        T_object_grasp=grasps.T_world_grasp.astype(np.float32),
        width_m=grasps.width_m.astype(np.float32),
        score=grasps.score.astype(np.float32),
        mu_min=np.asarray(mu_min, dtype=np.float32),
    )


def object_grasps(
    obj: SimObject,
    config: AntipodalConfig | None = None,
    sample_seed: int = 0,
    cache_dir: Path | None = None,
    *,
    gripper: GripperModel,
) -> Grasps:
    """Antipodal grasps of one object in its own frame for ``gripper``, best first (memory
    and disk cache).

    Args:
        obj: the object (prepared mesh and convex hulls, object frame).
        config: sampling parameters (part of the cache key); default ``AntipodalConfig()``.
        sample_seed: seed of the sampling, combined with the mesh hash (part of the key).
        cache_dir: folder of the entries; default ``cache_root() / "object_grasps"``.
        gripper: the gripper the grasps are collision-free for (its digest is in the key).

    Returns:
        Grasps whose ``T_world_grasp`` holds object-frame poses (N, 4, 4), ``width_m`` and
        ``score`` (the force-closure quality); no ``object_id``.
    """
    config = config if config is not None else AntipodalConfig()
    name = entry_name(obj, config, sample_seed, gripper)
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    key = f"{root}/{name}"
    cached = _MEMORY.get(key)
    if cached is not None:
        return cached
    path = root / name
    grasps = _read(path) if path.is_file() else None
    if grasps is None:
        entropy = int(obj.mesh.content_hash[:16], 16)
        rng = np.random.default_rng(np.random.SeedSequence([int(sample_seed), entropy]))
        fresh, mu_min = sample_object_grasps(obj, config, gripper, rng)
        _store(path, fresh, mu_min)
        grasps = _read(path) or fresh
    if len(_MEMORY) >= _MEMORY_LIMIT:
        _MEMORY.pop(next(iter(_MEMORY)))
    _MEMORY[key] = grasps
    return grasps


def clear_object_grasp_cache() -> None:
    """Forget the in-memory grasp sets (the disk entries stay)."""
    _MEMORY.clear()
