"""``shapenet:PATH``: the seed paper's object source, in either of its two public layouts.

- ShapeNetSem: ``PATH/models-OBJ/models/<id>.obj`` plus ``PATH/metadata.csv``, whose
  ``unit`` column scales model units to metres and whose ``up`` column gives the up axis.
  Objects keep their real size.
- ShapeNetCore v2: ``PATH/<synset>/<id>/models/model_normalized.obj``, normalised to a unit
  bounding-box diagonal with +y up. Each object is rescaled to a graspable size sampled
  from its id (so the size is the same on every machine), and turned z-up.

ShapeNet needs a registration to download, so the project never fetches it.
"""

from __future__ import annotations

import csv
import hashlib
from functools import partial
from pathlib import Path

import numpy as np
import trimesh

from hggd_sim.errors import ConfigError
from hggd_sim.objects.source import ObjectSource, load_mesh_file

#: ShapeNetCore objects are rescaled so their longest side is uniform in this range (metres)
#: and their shortest side at most :data:`CORE_MAX_MIN_SIDE_M`.
CORE_LONGEST_SIDE_M = (0.08, 0.20)
CORE_MAX_MIN_SIDE_M = 0.075


def _parse_vector(text: str, default: tuple[float, float, float]) -> np.ndarray:
    parts = [p for p in text.replace("\\,", ",").split(",") if p.strip()]
    if len(parts) != 3:
        return np.asarray(default, dtype=float)
    return np.asarray([float(p) for p in parts])


def _up_to_z(up: np.ndarray) -> np.ndarray:
    """4x4 rotation taking the unit vector ``up`` to +z."""
    up = up / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0])
    if np.allclose(up, z):
        return np.eye(4)
    if np.allclose(up, -z):
        return trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0])
    axis = np.cross(up, z)
    angle = np.arccos(np.clip(up @ z, -1, 1))
    return trimesh.transformations.rotation_matrix(angle, axis)


def _load_sem(path: Path, unit: float, up: np.ndarray) -> trimesh.Trimesh:
    mesh = load_mesh_file(path)
    mesh.apply_scale(unit)
    mesh.apply_transform(_up_to_z(up))
    return mesh


def _load_core(path: Path, seed: int, object_id: str) -> trimesh.Trimesh:
    mesh = load_mesh_file(path)
    mesh.apply_transform(_up_to_z(np.array([0.0, 1.0, 0.0])))
    digest = hashlib.sha256(f"{seed}/{object_id}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    extents = np.sort(mesh.extents)
    scale = rng.uniform(*CORE_LONGEST_SIDE_M) / extents[-1]
    scale = min(scale, CORE_MAX_MIN_SIDE_M / extents[0])
    mesh.apply_scale(scale)
    return mesh


def shapenet_sem_sources(root: Path, set_name: str) -> list[ObjectSource]:
    models = root / "models-OBJ" / "models"
    rows: dict[str, dict[str, str]] = {}
    with open(root / "metadata.csv", newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or "fullId" not in reader.fieldnames:
            raise ConfigError(str(root / "metadata.csv"), "fullId", "missing column")
        for row in reader:
            rows[row["fullId"].removeprefix("wss.")] = row
    sources = []
    for obj in sorted(models.glob("*.obj")):
        row = rows.get(obj.stem)
        if row is None:
            raise ConfigError(str(root / "metadata.csv"), "fullId", f"no row for model '{obj.stem}'")
        try:
            unit = float(row.get("unit") or 0.0)
        except ValueError as exc:
            raise ConfigError(
                str(root / "metadata.csv"), "unit", f"'{row['unit']}' for '{obj.stem}'"
            ) from exc
        if not unit > 0:
            raise ConfigError(str(root / "metadata.csv"), "unit", f"missing or not positive for '{obj.stem}'")
        up = _parse_vector(row.get("up", ""), (0.0, 0.0, 1.0))
        sources.append(ObjectSource(obj.stem, set_name, obj, generate=partial(_load_sem, obj, unit, up)))
    return sources


def shapenet_core_sources(root: Path, set_name: str, seed: int = 0) -> list[ObjectSource]:
    sources = []
    for obj in sorted(root.glob("*/*/models/model_normalized.obj")):
        synset, object_id = obj.parts[-4], obj.parts[-3]
        name = f"{synset}_{object_id}"
        sources.append(ObjectSource(name, set_name, obj, generate=partial(_load_core, obj, seed, name)))
    return sources


def shapenet_sources(root: Path, seed: int = 0, set_name: str | None = None) -> list[ObjectSource]:
    """Detect the layout under ``root`` and list its objects, sorted by name."""
    root = Path(root).expanduser()
    label = set_name or f"shapenet:{root}"
    if not root.is_dir():
        raise ConfigError("objects", "shapenet", f"'{root}' is not a folder")
    if (root / "metadata.csv").is_file() and (root / "models-OBJ" / "models").is_dir():
        sources = shapenet_sem_sources(root, label)
    else:
        sources = shapenet_core_sources(root, label, seed)
    if not sources:
        raise ConfigError(
            "objects",
            "shapenet",
            f"'{root}' holds neither ShapeNetSem (metadata.csv + models-OBJ/models/*.obj) "
            "nor ShapeNetCore v2 (<synset>/<id>/models/model_normalized.obj)",
        )
    return sources
