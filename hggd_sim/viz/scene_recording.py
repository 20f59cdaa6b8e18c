"""One static scene snapshot (meshes at their poses, camera, RGB-D, point cloud) as an ``.rrd``.

Used by ``hggd-sim scene --record``. Everything is logged ``static=True``: the file has no
timeline, just the scene as built and settled.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Protocol

import mujoco
import numpy as np

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.render.observation import Observation
from hggd_sim.render.pointcloud import depth_to_world_points
from hggd_sim.viz import archetypes as arch
from hggd_sim.viz import entities as ent
from hggd_sim.viz.mujoco_meshes import body_poses, visual_meshes
from hggd_sim.viz.recording import log_camera
from hggd_sim.viz.stream import close_recording, open_recording


class HasModelData(Protocol):
    """Anything holding a compiled MuJoCo model and its state (e.g. a built scene)."""

    model: mujoco.MjModel
    data: mujoco.MjData


def record_snapshot(
    path: str | os.PathLike[str],
    meshes: Mapping[str, arch.BodyMesh | tuple],
    poses: Mapping[str, np.ndarray],
    obs: Observation,
    points_world: np.ndarray,
    colors: np.ndarray | None = None,
    *,
    grasps: Grasps | None = None,
    top_k: int = 20,
    app_id: str = "hggd_sim_scene",
    recording_id: str | None = None,
) -> Path:
    """Write a static snapshot to ``path`` and return the path.

    Args:
        meshes: body name -> (vertices (V, 3) body frame, faces (F, 3), rgb colour).
        poses: body name -> T_world_body (4, 4); every mesh needs a pose.
        obs: the observation (camera pose, intrinsics, RGB-D).
        points_world: (N, 3) back-projected points, world frame, metres.
        colors: optional (N, 3) point colours.
        grasps: optional proposals to draw (the ``top_k`` best, coloured by score).
    """
    missing = sorted(set(meshes) - set(poses))
    if missing:
        raise ValueError(f"meshes without a pose: {missing}")
    rec = open_recording(path, app_id, recording_id)
    try:
        for name in sorted(meshes):
            rec.log(
                ent.scene_body(name),
                arch.mesh3d(meshes[name]),
                arch.transform3d(poses[name]),
                static=True,
            )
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
    scene: HasModelData,
    obs: Observation,
    *,
    grasps: Grasps | None = None,
    top_k: int = 20,
    app_id: str = "hggd_sim_scene",
    recording_id: str | None = None,
) -> Path:
    """Snapshot a MuJoCo scene: every visual body at its current pose, the observation and its
    back-projected, RGB-coloured point cloud. ``scene.data`` must be forwarded."""
    meshes = visual_meshes(scene.model)
    poses = body_poses(scene.model, scene.data, meshes)
    valid = obs.depth_m > 0
    points = depth_to_world_points(obs.depth_m, obs.K, obs.T_world_camera)
    return record_snapshot(
        path,
        meshes,
        poses,
        obs,
        points,
        obs.rgb[valid],
        grasps=grasps,
        top_k=top_k,
        app_id=app_id,
        recording_id=recording_id,
    )
