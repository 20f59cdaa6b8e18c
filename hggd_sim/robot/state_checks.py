"""Checks on the live simulation state that measure a grasp attempt.

All functions read ``MjData`` after ``mj_step``/``mj_forward`` (the contact list is current)
and never change it.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hggd_sim.robot.handles import RobotHandles
from hggd_sim.scene.parking import is_parked

#: MuJoCo warnings that mean the simulation is no longer trustworthy.
_FATAL_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
)


@dataclass(frozen=True)
class Workspace:
    """Where objects count as on the table.

    Attributes:
        center_xy: (2,) world xy of the workspace centre.
        radius_m: an object whose centre is farther than this (in xy) is off the table.
        drop_m: an object whose centre is this far below the table top is off the table.
    """

    center_xy: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.45
    drop_m: float = 0.05


def robot_scene_contacts(data: mujoco.MjData, handles: RobotHandles, max_dist_m: float = 0.0) -> np.ndarray:
    """(M, 2) geom ids (robot geom, scene geom) of contacts closer than ``max_dist_m``.

    A scene geom is any geom not on the robot: the table, objects, walls.
    """
    if data.ncon == 0:
        return np.zeros((0, 2), dtype=np.int64)
    geom = data.contact.geom
    robot = handles.robot_geom[geom]
    mixed = (robot[:, 0] != robot[:, 1]) & (data.contact.dist < max_dist_m)
    pairs = geom[mixed]
    flip = ~handles.robot_geom[pairs[:, 0]]
    pairs[flip] = pairs[flip][:, ::-1]
    return pairs.astype(np.int64)


def objects_between_fingers(data: mujoco.MjData, handles: RobotHandles) -> list[int]:
    """Indices of the objects touching both the left and the right distal finger links."""
    if data.ncon == 0:
        return []
    geom = data.contact.geom
    obj = handles.geom_object[geom]
    side = handles.finger_side[geom]
    touches = np.zeros((handles.n_objects, 3), dtype=bool)
    for a, b in ((0, 1), (1, 0)):
        hit = (obj[:, a] >= 0) & (side[:, b] > 0)
        touches[obj[hit, a], side[hit, b]] = True
    return [int(i) for i in np.flatnonzero(touches[:, 1] & touches[:, 2])]


def held_object(data: mujoco.MjData, handles: RobotHandles, prefer: int = -1) -> int:
    """The object between the fingers (``prefer`` if it is one of several), or -1."""
    between = objects_between_fingers(data, handles)
    if not between:
        return -1
    return prefer if prefer in between else between[0]


def object_positions(data: mujoco.MjData, handles: RobotHandles) -> np.ndarray:
    """(n_objects, 3) world positions of the object body frames."""
    return data.xpos[handles.object_body].copy()


def nearest_object(
    data: mujoco.MjData, handles: RobotHandles, point: np.ndarray, candidates: np.ndarray
) -> int:
    """Index of the candidate object whose centre is nearest ``point`` (3,), or -1."""
    idx = np.flatnonzero(candidates)
    if len(idx) == 0:
        return -1
    dist = np.linalg.norm(data.xpos[handles.object_body[idx]] - point, axis=1)
    return int(idx[np.argmin(dist)])


def on_table(data: mujoco.MjData, handles: RobotHandles, workspace: Workspace) -> np.ndarray:
    """(n_objects,) bool: centre above (table top - drop) and within the workspace radius."""
    p = data.xpos[handles.object_body]
    radial = np.linalg.norm(p[:, :2] - np.asarray(workspace.center_xy), axis=1)
    return (p[:, 2] >= handles.table_top_z - workspace.drop_m) & (radial <= workspace.radius_m)


def removed_objects(model: mujoco.MjModel, handles: RobotHandles) -> np.ndarray:
    """(n_objects,) bool: objects parked out of the scene (:mod:`hggd_sim.scene.parking`)."""
    return np.array(
        [is_parked(model, np.flatnonzero(handles.geom_object == i)) for i in range(handles.n_objects)]
    )


def warning_counts(data: mujoco.MjData) -> np.ndarray:
    """Counts of the fatal MuJoCo warnings so far (compare before and after a run)."""
    return np.array([data.warning[w].number for w in _FATAL_WARNINGS])


def state_invalid(data: mujoco.MjData, warnings_before: np.ndarray, max_qvel: float = 1e3) -> bool:
    """NaN/inf or runaway velocities, or a new fatal MuJoCo warning since ``warnings_before``."""
    if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()):
        return True
    if np.abs(data.qvel).max(initial=0.0) > max_qvel:
        return True
    return bool((warning_counts(data) > warnings_before).any())
