"""Taking an object out of a live scene without recompiling: park it far away.

A parked object is teleported to its own spot far outside the camera's view, its velocity
zeroed, and its geoms moved from the scene's contact bit (1) to :data:`PARK_CONTACT_BIT`,
which only the parking shelf of builder scenes carries: it rests on the shelf and touches
nothing else. Its body is also made weightless (``gravcomp = 1``), which holds it in place
in scenes without a shelf whose model has gravity compensation (the robot arm has it).
"""

from __future__ import annotations

import mujoco
import numpy as np

#: Contact bit of the scene (table, robot, objects) and of the parking shelf.
SCENE_CONTACT_BIT = 1
PARK_CONTACT_BIT = 2
PARK_ORIGIN = np.array([0.0, 3.0, 0.0])
PARK_SPACING = 0.4


def park_position(i: int, radius_m: float) -> np.ndarray:
    """Where object i rests once removed (its centre, just above the shelf)."""
    return PARK_ORIGIN + np.array([PARK_SPACING * i, 0.0, radius_m + 0.002])


def park_object(
    model: mujoco.MjModel, data: mujoco.MjData, i: int, body_id: int, qpos_adr: int, dof_adr: int
) -> None:
    """Park object ``i`` (free body ``body_id`` with its free joint at ``qpos_adr``/``dof_adr``)."""
    geoms = (model.geom_bodyid == body_id) & ((model.geom_contype | model.geom_conaffinity) != 0)
    vertices = [model.geom_rbound[g] for g in np.flatnonzero(geoms)]
    data.qpos[qpos_adr : qpos_adr + 3] = park_position(i, max(vertices, default=0.05))
    data.qpos[qpos_adr + 3 : qpos_adr + 7] = [1.0, 0.0, 0.0, 0.0]
    data.qvel[dof_adr : dof_adr + 6] = 0.0
    model.geom_contype[geoms] = PARK_CONTACT_BIT
    model.geom_conaffinity[geoms] = PARK_CONTACT_BIT
    model.body_gravcomp[body_id] = 1.0
    mujoco.mj_forward(model, data)


def is_parked(model: mujoco.MjModel, geom_ids: np.ndarray) -> bool:
    """Whether no geom of ``geom_ids`` collides with the scene any more."""
    bits = model.geom_contype[geom_ids] | model.geom_conaffinity[geom_ids]
    return not np.any(bits & SCENE_CONTACT_BIT)
