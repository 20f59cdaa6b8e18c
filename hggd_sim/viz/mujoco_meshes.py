"""Visual meshes and body poses of a MuJoCo model, in the form the recorders take.

Each body with visual geoms (group <= ``max_group``, alpha > 0; MuJoCo's viewer shows groups
0-2, and the scene keeps collision hulls in group 3) becomes one :class:`BodyMesh` in its body
frame, its geoms merged, coloured per vertex (material rgba if the geom has a material, else
the geom rgba). Planes become a finite square; height fields and SDFs are skipped.
"""

from __future__ import annotations

from collections.abc import Iterable

import mujoco
import numpy as np
import trimesh

from hggd_sim.transforms import make_T, pose_to_T
from hggd_sim.viz.archetypes import BodyMesh

#: Half-size of the square drawn for an infinite plane (size 0 in MuJoCo).
PLANE_HALF_SIZE_M = 1.0


def body_name(model: mujoco.MjModel, body_id: int) -> str:
    """The body's name, or ``body_<id>`` for an unnamed body."""
    return model.body(body_id).name or f"body_{body_id}"


def geom_mesh(model: mujoco.MjModel, geom_id: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices (V, 3) geom frame, faces (F, 3)) of one geom; None for hfield and SDF geoms."""
    kind = int(model.geom_type[geom_id])
    size = model.geom_size[geom_id]
    G = mujoco.mjtGeom
    if kind == int(G.mjGEOM_MESH):
        mid = int(model.geom_dataid[geom_id])
        v0, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        f0, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        return model.mesh_vert[v0 : v0 + nv].astype(np.float64), model.mesh_face[f0 : f0 + nf]
    if kind == int(G.mjGEOM_PLANE):
        hx = size[0] if size[0] > 0 else PLANE_HALF_SIZE_M
        hy = size[1] if size[1] > 0 else PLANE_HALF_SIZE_M
        v = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
        return v, np.array([[0, 1, 2], [0, 2, 3]])
    if kind == int(G.mjGEOM_BOX):
        t = trimesh.creation.box(extents=2.0 * size)
    elif kind == int(G.mjGEOM_SPHERE):
        t = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif kind == int(G.mjGEOM_ELLIPSOID):
        t = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        t.vertices = t.vertices * size
    elif kind == int(G.mjGEOM_CYLINDER):
        t = trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=24)
    elif kind == int(G.mjGEOM_CAPSULE):
        t = trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[16, 16])
    else:
        return None
    return np.asarray(t.vertices, dtype=np.float64), np.asarray(t.faces)


def geom_rgba(model: mujoco.MjModel, geom_id: int) -> np.ndarray:
    """(4,) float rgba in [0, 1]: the material's if the geom has one, else the geom's."""
    mat = int(model.geom_matid[geom_id])
    return np.array(model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[geom_id], dtype=np.float64)


def _visual_geoms(model: mujoco.MjModel, max_group: int):
    """Yield (geom id, body id, vertices (V, 3) body frame, faces (F, 3), rgba (4,)) of each visual geom."""
    for g in range(model.ngeom):
        rgba = geom_rgba(model, g)
        if model.geom_group[g] > max_group or rgba[3] <= 0.0:
            continue
        mesh = geom_mesh(model, g)
        if mesh is None:
            continue
        v, f = mesh
        T_body_geom = pose_to_T(model.geom_pos[g], model.geom_quat[g])
        yield g, int(model.geom_bodyid[g]), v @ T_body_geom[:3, :3].T + T_body_geom[:3, 3], f, rgba


def _merge(parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> BodyMesh:
    vertices, faces, colors, offset = [], [], [], 0
    for v, f, rgba in parts:
        vertices.append(v)
        faces.append(np.asarray(f, dtype=np.int64) + offset)
        colors.append(np.tile(rgba, (len(v), 1)))
        offset += len(v)
    return BodyMesh(np.concatenate(vertices), np.concatenate(faces), np.concatenate(colors))


def visual_meshes(model: mujoco.MjModel, max_group: int = 2, world_body: bool = True) -> dict[str, BodyMesh]:
    """Body name -> its merged visual mesh in the body frame (bodies without one are left out).

    ``world_body=False`` leaves out the world body's geoms (see :func:`world_geom_meshes`).
    """
    parts: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    for _, b, v, f, rgba in _visual_geoms(model, max_group):
        if b != 0 or world_body:
            parts.setdefault(b, []).append((v, f, rgba))
    return {body_name(model, b): _merge(parts[b]) for b in sorted(parts)}


def world_geom_meshes(
    model: mujoco.MjModel, max_group: int = 2, skip: Iterable[str] = ()
) -> dict[str, BodyMesh]:
    """Geom name -> mesh (world frame) of each visual geom of the world body (table, floor).

    Args:
        skip: geom names left out (helper geometry such as the parking shelf).
    """
    skipped = set(skip)
    out: dict[str, BodyMesh] = {}
    for g, b, v, f, rgba in _visual_geoms(model, max_group):
        name = model.geom(g).name or f"geom_{g}"
        if b == 0 and name not in skipped:
            out[name] = _merge([(v, f, rgba)])
    return out


def body_poses(
    model: mujoco.MjModel, data: mujoco.MjData, names: Iterable[str] | None = None
) -> dict[str, np.ndarray]:
    """Body name -> T_world_body (4, 4) from ``data`` (after mj_forward or mj_step).

    Args:
        names: the bodies wanted (e.g. the keys of :func:`visual_meshes`); all by default.
    """
    wanted = None if names is None else set(names)
    out: dict[str, np.ndarray] = {}
    for b in range(model.nbody):
        name = body_name(model, b)
        if wanted is None or name in wanted:
            out[name] = make_T(data.xmat[b].reshape(3, 3), data.xpos[b])
    if wanted is not None and wanted - set(out):
        raise KeyError(f"no bodies named {sorted(wanted - set(out))}")
    return out
