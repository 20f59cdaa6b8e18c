"""Mesh preparation: clean a raw mesh into a simulation-ready object mesh.

Steps, in order: reject non-finite vertices; snap them to the grid (below); merge duplicate
vertices; drop degenerate and duplicate faces; fix the winding so normals point outwards;
check the volume and size; re-centre on the centre of mass snapped to the grid. Everything
is in metres.

The grid makes a prepared mesh the same bytes on every CPU. Generated meshes differ in their
last bits between machines (numpy dispatches ``power``, ``arccos`` and other functions to
CPU-specific SIMD code), and the centre of mass carries that noise into every vertex, even
into coordinates that should be zero, whose floating-point bits it then decides. Snapped to
multiples of :data:`GRID_M` before anything is computed from them, noise far below the grid
gives the same vertices, and every later step works on identical input. Re-centring by a grid point
keeps the vertices on the grid exactly, so the content hash (of the integer grid
coordinates) names exactly the mesh that the simulation, the renderer, CoACD and the grasp
sampler are given.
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
#: Vertex grid (2^-30 m, about 0.93 nm): finer than every tolerance of the cleaning (vertices
#: merge at 1e-7 m, faces lower than 1e-9 m are degenerate), a power of two so that snapping
#: and re-centring are exact in float64.
GRID_M = 2.0**-30


@dataclass(frozen=True)
class PreparedMesh:
    """A cleaned mesh in its own object frame, origin at the centre of mass (to GRID_M / 2).

    Attributes:
        name: the source name.
        set_name: the set it came from.
        vertices: (V, 3) float64, metres, object frame, integer multiples of GRID_M.
        faces: (F, 3) int64, outward winding.
        volume_m3: enclosed volume (of the convex hull where the mesh is not watertight).
        watertight: whether the cleaned mesh is closed; if not, volume and centre of mass
            come from its convex hull.
        content_hash: sha256 of the vertices in grid units (int64) and the faces (int32),
            little-endian; the cache key.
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


def snap_to_grid(values: np.ndarray) -> np.ndarray:
    """``values`` (any shape, metres) rounded to the nearest multiple of GRID_M (float64)."""
    return np.round(np.asarray(values, dtype=np.float64) / GRID_M) * GRID_M


def grid_units(values: np.ndarray) -> np.ndarray:
    """``values`` (any shape, metres) as int64 multiples of GRID_M, little-endian. Raises
    ValueError where a value is not on the grid (or too large for int64)."""
    scaled = np.asarray(values, dtype=np.float64) / GRID_M
    if not np.all(np.abs(scaled) < 2.0**62) or not np.array_equal(scaled, np.round(scaled)):
        raise ValueError("values are not multiples of GRID_M: snap them with snap_to_grid first")
    return scaled.astype("<i8")


def mesh_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """sha256 of (V, 3) vertices on the grid (metres) and (F, 3) faces: the same on every
    machine for the same mesh."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(grid_units(vertices)).tobytes())
    h.update(np.ascontiguousarray(faces, dtype="<i4").tobytes())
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

    mesh = trimesh.Trimesh(snap_to_grid(vertices), faces, process=False)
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

    vertices = np.asarray(mesh.vertices) - snap_to_grid(com)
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
