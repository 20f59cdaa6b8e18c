"""``mesh-dir:PATH``: a user's folder of OBJ/STL/PLY files, with an optional scale to metres."""

from __future__ import annotations

from pathlib import Path

from hggd_sim.errors import ConfigError
from hggd_sim.objects.source import ObjectSource

MESH_SUFFIXES = (".obj", ".stl", ".ply")


def mesh_dir_sources(path: Path, scale: float = 1.0, set_name: str | None = None) -> list[ObjectSource]:
    """Every mesh file directly in ``path`` (sorted), named by its file stem."""
    path = Path(path).expanduser()
    if not path.is_dir():
        raise ConfigError("objects", "mesh-dir", f"'{path}' is not a folder")
    if not scale > 0:
        raise ConfigError("objects", "mesh-dir scale", f"must be positive, got {scale}")
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
    if not files:
        raise ConfigError("objects", "mesh-dir", f"'{path}' holds no {', '.join(MESH_SUFFIXES)} files")
    label = set_name or f"mesh-dir:{path}"
    return [ObjectSource(p.stem, label, p, scale) for p in files]
