"""Mesh preparation: clean a raw mesh into a simulation-ready object mesh.

Steps, in order: reject non-finite vertices; merge duplicate vertices; drop degenerate
and duplicate faces; fix the winding so normals point outwards; re-centre on the centre
of mass; check the volume and size. Everything is in metres.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import trimesh

from hggd_sim.errors import MeshError
from hggd_sim.objects.source import ObjectSource

#: Smallest accepted volume (1 cm^3): below it a mesh is flat or a speck.
MIN_VOLUME_M3 = 1e-6
#: Largest accepted extent: anything bigger is almost surely in millimetres.
MAX_EXTENT_M = 1.0


@dataclass(frozen=True)
class PreparedMesh:
    """A cleaned mesh in its own object frame, origin at the centre of mass.

    Attributes:
        name: the source name.
        set_name: the set it came from.
        vertices: (V, 3) float64, metres, object frame.
        faces: (F, 3) int64, outward winding.
        volume_m3: enclosed volume (of the convex hull where the mesh is not watertight).
        watertight: whether the cleaned mesh is closed; if not, volume and centre of mass
            come from its convex hull.
        content_hash: sha256 of the cleaned vertices (float32) and faces; the cache key.
    """

    name: str
    set_name: str
    vertices: np.ndarray
    faces: np.ndarray
    volume_m3: float
    watertight: bool
    content_hash: str

    def trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @property
    def extents_m(self) -> np.ndarray:
        """(3,) axis-aligned extents in the object frame."""
        return self.vertices.max(0) - self.vertices.min(0)


def mesh_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype=np.float32).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int32).tobytes())
    return h.hexdigest()


def prepare_mesh(raw: trimesh.Trimesh, label: str, name: str = "", set_name: str = "") -> PreparedMesh:
    """Clean ``raw`` (metres). Raises MeshError naming ``label`` and the problem."""
    vertices = np.asarray(raw.vertices, dtype=np.float64)
    faces = np.asarray(raw.faces, dtype=np.int64)
    if len(faces) == 0 or len(vertices) < 4:
        raise MeshError(label, "has no triangles")
    if not np.all(np.isfinite(vertices)):
        raise MeshError(label, "has NaN or infinite vertex coordinates")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(label, "has faces that index missing vertices")

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    mesh.merge_vertices(digits_vertex=7)
    mesh.update_faces(mesh.nondegenerate_faces(height=1e-9))
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < 4:
        raise MeshError(label, "has fewer than 4 non-degenerate faces")
    trimesh.repair.fix_winding(mesh)
    trimesh.repair.fix_inversion(mesh)

    extent = float(np.max(mesh.extents))
    if extent > MAX_EXTENT_M:
        raise MeshError(
            label,
            f"is {extent:.3g} m across, larger than {MAX_EXTENT_M} m: wrong units? set a scale",
        )
    watertight = bool(mesh.is_watertight)
    try:
        hull = mesh.convex_hull
        hull_volume = float(hull.volume)
    except Exception:  # qhull fails on flat or collinear point sets
        hull, hull_volume = None, 0.0
    if hull is None or hull_volume < MIN_VOLUME_M3:
        raise MeshError(
            label, f"has zero volume (convex hull {hull_volume * 1e6:.3g} cm^3): flat or degenerate"
        )
    if watertight and mesh.volume > MIN_VOLUME_M3:
        volume, com = float(mesh.volume), np.asarray(mesh.center_mass)
    else:
        watertight = False
        volume, com = hull_volume, np.asarray(hull.center_mass)

    vertices = np.asarray(mesh.vertices) - com
    faces = np.asarray(mesh.faces, dtype=np.int64)
    return PreparedMesh(
        name=name,
        set_name=set_name,
        vertices=vertices,
        faces=faces,
        volume_m3=volume,
        watertight=watertight,
        content_hash=mesh_hash(vertices, faces),
    )


def prepare_source(source: ObjectSource) -> PreparedMesh:
    """Load and prepare one object source."""
    return prepare_mesh(source.load_raw(), source.label, source.name, source.set_name)
