"""Simulation-ready objects: a prepared mesh, its convex hulls, mass and friction."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

from hggd_sim.errors import HggdSimError
from hggd_sim.objects.decompose import DecompositionParams, decompose
from hggd_sim.objects.prepare import PreparedMesh, prepare_source
from hggd_sim.objects.source import ObjectSource

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ObjectPhysics:
    """Physical properties given to every object.

    Attributes:
        density_kg_m3: mass = density x volume.
        friction: sliding friction coefficient of the object geoms.
    """

    density_kg_m3: float = 500.0
    friction: float = 1.0


@dataclass(frozen=True)
class SimObject:
    """An object ready for a scene.

    Attributes:
        mesh: the prepared visual mesh (object frame, origin at the centre of mass).
        hulls: convex parts, each (V_k, 3) float64 in the object frame.
        mass_kg: density x volume, where the volume is the mesh's if it is watertight and
            the summed hull volume otherwise.
        friction: sliding friction coefficient.
    """

    mesh: PreparedMesh
    hulls: tuple[np.ndarray, ...]
    mass_kg: float
    friction: float

    @property
    def name(self) -> str:
        return self.mesh.name

    @property
    def set_name(self) -> str:
        return self.mesh.set_name


def hull_volume(points: np.ndarray) -> float:
    return float(ConvexHull(points).volume)


def load_object(
    source: ObjectSource,
    physics: ObjectPhysics = ObjectPhysics(),
    params: DecompositionParams = DecompositionParams(),
    cache_dir: Path | None = None,
) -> SimObject:
    """Prepare and decompose one source (decomposition from the cache when present)."""
    mesh = prepare_source(source)
    hulls = tuple(decompose(mesh, params, cache_dir))
    volume = mesh.volume_m3 if mesh.watertight else sum(hull_volume(h) for h in hulls)
    return SimObject(mesh, hulls, physics.density_kg_m3 * volume, physics.friction)


def load_objects(
    sources: Sequence[ObjectSource],
    physics: ObjectPhysics = ObjectPhysics(),
    params: DecompositionParams = DecompositionParams(),
    cache_dir: Path | None = None,
) -> list[SimObject]:
    """Load many sources; a bad one is skipped with a warning and never stops the batch."""
    objects = []
    for source in sources:
        try:
            objects.append(load_object(source, physics, params, cache_dir))
        except HggdSimError as exc:
            log.warning("skipping object %s: %s", source.label, exc)
    return objects
