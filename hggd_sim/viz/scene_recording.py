"""One static scene snapshot (meshes at their poses, camera, RGB-D, point cloud) as an ``.rrd``.

Used by ``hggd-sim scene --record``. Everything is logged ``static=True``: the file has no
timeline, just the scene as built and settled. A MuJoCo scene is laid out as an episode
recording is (:mod:`hggd_sim.viz.scene_layout`): the table at ``world/scene/<geom>``, each
object at ``world/objects/<name>`` with its properties, the robot links at
``world/robot/<link>``; the floor, the parking shelf and removed objects are left out.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import rerun as rr

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.render.observation import Observation
from hggd_sim.render.pointcloud import depth_to_world_points
from hggd_sim.viz import archetypes as arch
from hggd_sim.viz import entities as ent
from hggd_sim.viz.perception import log_camera
from hggd_sim.viz.scene_layout import HasObjects, scene_layout
from hggd_sim.viz.stream import close_recording, open_recording

#: An entity path: parts, or a plain body name (``world/scene/<name>``).
EntityKey = str | tuple[str, ...]


def record_snapshot(
    path: str | os.PathLike[str],
    meshes: Mapping[EntityKey, arch.BodyMesh | tuple],
    poses: Mapping[EntityKey, np.ndarray],
    obs: Observation,
    points_world: np.ndarray,
    colors: np.ndarray | None = None,
    *,
    properties: Mapping[EntityKey, Mapping[str, str | float | int]] | None = None,
    grasps: Grasps | None = None,
    top_k: int = 20,
    app_id: str = "hggd_sim_scene",
    recording_id: str | None = None,
) -> Path:
    """Write a static snapshot to ``path`` and return the path.

    Args:
        meshes: entity path (a tuple of parts, or a body name: ``world/scene/<name>``) ->
            (vertices (V, 3) in that entity's frame, faces (F, 3), rgb colour).
        poses: the same keys -> T_world_entity (4, 4); every mesh needs a pose.
        obs: the observation (camera pose, intrinsics, RGB-D).
        points_world: (N, 3) back-projected points, world frame, metres.
        colors: optional (N, 3) point colours.
        properties: optional, per key, name -> value shown on hover.
        grasps: optional proposals to draw (the ``top_k`` best, coloured by score).
    """
    missing = sorted(set(meshes) - set(poses), key=str)
    if missing:
        raise ValueError(f"meshes without a pose: {missing}")
    properties = properties or {}
    rec = open_recording(path, app_id, recording_id)
    try:
        for key in sorted(meshes, key=str):
            entity = list(key) if isinstance(key, tuple) else ent.scene_body(key)
            extra = [rr.AnyValues(**dict(properties[key]))] if properties.get(key) else []
            rec.log(entity, arch.mesh3d(meshes[key]), arch.transform3d(poses[key]), *extra, static=True)
        log_camera(rec, obs, points_world, colors, static=True)
        if grasps is not None:
            strips = arch.proposal_strips(grasps, top_k, radius_m=0.0015)
            if strips is not None:
                rec.log(ent.GRASP_PROPOSALS, strips, static=True)
    finally:
        close_recording(rec)
    return Path(path)


def record_scene(
    path: str | os.PathLike[str],
    scene: HasObjects,
    obs: Observation,
    *,
    grasps: Grasps | None = None,
    top_k: int = 20,
    app_id: str = "hggd_sim_scene",
    recording_id: str | None = None,
) -> Path:
    """Snapshot a built scene on the episode recordings' layout: every part at its current
    pose, the observation and its back-projected, RGB-coloured point cloud. ``scene.data``
    must be forwarded; objects with ``scene.active`` False are left out."""
    layout = scene_layout(scene)
    data = scene.data
    active = np.asarray(getattr(scene, "active", np.ones(len(scene.objects), dtype=bool)), dtype=bool)
    meshes: dict[EntityKey, arch.BodyMesh] = {}
    poses: dict[EntityKey, np.ndarray] = {}
    properties: dict[EntityKey, dict[str, str | float | int]] = {}
    for name, mesh in layout.fixed.items():
        key = tuple(ent.scene_body(name))
        meshes[key], poses[key] = mesh, np.eye(4)
    for body in layout.bodies:
        if body.object_index is not None and not active[body.object_index]:
            continue
        key = tuple(body.path)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = data.xmat[body.body_id].reshape(3, 3), data.xpos[body.body_id]
        meshes[key], poses[key], properties[key] = body.mesh, T, body.properties
    valid = obs.depth_m > 0
    points = depth_to_world_points(obs.depth_m, obs.K, obs.T_world_camera)
    return record_snapshot(
        path,
        meshes,
        poses,
        obs,
        points,
        obs.rgb[valid],
        properties=properties,
        grasps=grasps,
        top_k=top_k,
        app_id=app_id,
        recording_id=recording_id,
    )
