"""An object source: one named mesh of an object set, loaded on demand."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from hggd_sim.errors import MeshError


@dataclass(frozen=True)
class ObjectSource:
    """A mesh that an object set resolves to.

    Attributes:
        name: unique within its set, e.g. ``025_mug`` or ``proc_007_mug``.
        set_name: the set spec it came from, e.g. ``ycb-test``.
        path: the mesh file, or None for generated meshes.
        scale: factor from file units to metres.
        generate: for generated meshes, a function returning the mesh in metres.
    """

    name: str
    set_name: str
    path: Path | None = None
    scale: float = 1.0
    generate: Callable[[], trimesh.Trimesh] | None = field(default=None, compare=False)

    @property
    def label(self) -> str:
        """How error messages name this source: its file, or set/name for generated ones."""
        return str(self.path) if self.path is not None else f"{self.set_name}/{self.name}"

    def load_raw(self) -> trimesh.Trimesh:
        """The mesh in metres, before preparation. Raises MeshError naming the file."""
        if self.generate is not None:
            mesh = self.generate()
        else:
            mesh = load_mesh_file(self.path)
        if self.scale != 1.0:
            mesh = mesh.copy()
            mesh.apply_scale(self.scale)
        return mesh


def load_mesh_file(path: Path | None) -> trimesh.Trimesh:
    """Load one OBJ/STL/PLY file as a single triangle mesh, with a clear error if it is not one."""
    if path is None:
        raise MeshError("<no path>", "no mesh file given")
    path = Path(path)
    if not path.is_file():
        raise MeshError(str(path), "file does not exist")
    if path.stat().st_size == 0:
        raise MeshError(str(path), "file is empty")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise MeshError(str(path), f"cannot be read as a mesh ({type(exc).__name__}: {exc})") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(str(path), "contains no triangles")
    if not np.all(np.isfinite(loaded.vertices)):
        raise MeshError(str(path), "has NaN or infinite vertex coordinates")
    return loaded
