"""After an attempt: take the grasped object out of the scene and bring the arm home.

Removing an object parks it (:mod:`hggd_sim.scene.parking`): teleported far outside the
camera's view, its contacts moved off the scene's contact bit and its body made weightless,
all through ``MjModel``/``MjData`` fields, so the model is not recompiled and the remaining
objects keep their exact state.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hggd_sim.errors import SimulationError
from hggd_sim.robot.execute import GraspExecutor
from hggd_sim.robot.handles import RobotHandles
from hggd_sim.robot.motion import StepGuard, follow, move_gripper
from hggd_sim.robot.planning import line_poses
from hggd_sim.scene.parking import park_object


def remove_object(model: mujoco.MjModel, data: mujoco.MjData, handles: RobotHandles, index: int) -> None:
    """Take object ``index`` out of the scene (:func:`hggd_sim.scene.parking.park_object`)."""
    park_object(
        model,
        data,
        index,
        int(handles.object_body[index]),
        int(handles.object_qpos[index]),
        int(handles.object_dof[index]),
    )


def return_home(executor: GraspExecutor, data: mujoco.MjData, physics: bool = True) -> bool:
    """Open the gripper and bring the arm back to its home pose.

    With ``physics``: open (stepping until the fingers stop), rise straight up to the safe
    height if below it, then a joint-space move home. Without: set the home pose and an
    open gripper directly (instantaneous; objects touching the robot are left hanging).

    Returns:
        True if the arm ended at home (within 1 mrad per joint), False if it could not get
        there (the simulation became invalid or the retreat IK failed).
    """
    m, h = executor.model, executor.handles
    if not physics:
        _teleport_home(executor, data)
        return True
    guard = StepGuard(data, executor.options.validity_every)
    try:
        move_gripper(m, data, h, guard, close=False, min_s=0.1, max_s=0.6)
        q = data.qpos[h.arm_qpos].copy()
        path = [q]
        T = executor.ik.forward(q)
        safe_z = h.table_top_z + executor.options.planning.safe_z_m
        if T[2, 3] < safe_z:
            high = T.copy()
            high[2, 3] = safe_z
            results = executor.ik.solve_path(line_poses(T, high, 0.02)[1:], q)
            if results[-1].converged:
                path += [r.q for r in results]
        up = executor.timed(np.array(path), executor.options.lift_speed_m_s)
        home = executor.timed(np.array([path[-1], executor.home_q]), None, 2.5)
        for trajectory in (up, home):
            follow(m, data, h, executor.setpoints(trajectory), guard)
        for _ in range(int(round(0.1 / m.opt.timestep))):
            mujoco.mj_step(m, data)
        guard.check(data)
    except SimulationError:
        return False
    return bool(np.abs(data.qpos[h.arm_qpos] - executor.home_q).max() < 1e-3)


def _teleport_home(executor: GraspExecutor, data: mujoco.MjData) -> None:
    h = executor.handles
    data.qpos[h.arm_qpos] = executor.home_q
    data.qvel[h.arm_dof] = 0.0
    data.ctrl[h.arm_ctrl] = executor.home_q
    data.qpos[h.finger_qpos] = executor.model.qpos0[h.finger_qpos]
    data.qvel[h.finger_dof] = 0.0
    data.ctrl[h.gripper_ctrl] = h.gripper.ctrl_open
    mujoco.mj_forward(executor.model, data)
