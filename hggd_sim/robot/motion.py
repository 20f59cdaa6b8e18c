"""Run the robot in physics: stream arm setpoints, wait, close or open the 2F-85.

Every loop here steps the live ``MjData`` and checks it every few steps with a
:class:`StepGuard`, which raises :class:`hggd_sim.errors.SimulationError` on NaN, runaway
velocities or a new fatal MuJoCo warning (the caller turns that into ``sim_error``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hggd_sim.errors import SimulationError
from hggd_sim.robot.handles import RobotHandles
from hggd_sim.robot.state_checks import robot_scene_contacts, state_invalid, warning_counts


class StepGuard:
    """Checks the state every ``every`` steps against the warnings present at creation."""

    def __init__(self, data: mujoco.MjData, every: int = 20) -> None:
        self.warnings = warning_counts(data)
        self.every = max(1, every)

    def __call__(self, data: mujoco.MjData, step: int) -> None:
        if step % self.every == 0:
            self.check(data)

    def check(self, data: mujoco.MjData) -> None:
        if state_invalid(data, self.warnings):
            raise SimulationError(f"invalid simulation state at t = {data.time:.3f} s")


@dataclass(frozen=True)
class ContactWatch:
    """Stop a motion at the first robot-scene contact.

    Attributes:
        allow_pad_touch_from: step index from which finger-pad contacts with objects are
            allowed (the end of an approach); None never allows them.
    """

    allow_pad_touch_from: int | None = None


def follow(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    handles: RobotHandles,
    setpoints: np.ndarray,
    guard: StepGuard,
    watch: ContactWatch | None = None,
) -> tuple[int, int] | None:
    """Apply arm setpoints (N, 6), one per physics step.

    Returns:
        With ``watch``, the first offending (robot geom, scene geom) contact, at which the
        motion stops; otherwise (or without contact) None.
    """
    ctrl = handles.arm_ctrl
    touch_from = np.inf
    if watch is not None and watch.allow_pad_touch_from is not None:
        touch_from = watch.allow_pad_touch_from
    for k, setpoint in enumerate(setpoints):
        data.ctrl[ctrl] = setpoint
        mujoco.mj_step(model, data)
        guard(data, k)
        if watch is not None and data.ncon:
            pairs = robot_scene_contacts(data, handles)
            if k >= touch_from and len(pairs):
                allowed = handles.pad_geom[pairs[:, 0]] & (handles.geom_object[pairs[:, 1]] >= 0)
                pairs = pairs[~allowed]
            if len(pairs):
                return int(pairs[0, 0]), int(pairs[0, 1])
    return None


def wait(model: mujoco.MjModel, data: mujoco.MjData, duration_s: float, guard: StepGuard) -> None:
    """Step for ``duration_s`` with the controls as they are (in chunks of guard checks)."""
    remaining = int(round(duration_s / model.opt.timestep))
    while remaining > 0:
        n = min(guard.every, remaining)
        mujoco.mj_step(model, data, n)
        guard.check(data)
        remaining -= n


def move_gripper(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    handles: RobotHandles,
    guard: StepGuard,
    close: bool,
    min_s: float = 0.1,
    max_s: float = 0.8,
    still_rad_s: float = 0.05,
) -> float:
    """Command the 2F-85 closed (ctrl 255) or open (0) and step until its fingers stop.

    The fingers have stopped once the driver joint turns slower than ``still_rad_s`` for 5
    steps in a row, after at least ``min_s`` and at most ``max_s``.

    Returns:
        The time it took, seconds.
    """
    dt = model.opt.timestep
    data.ctrl[handles.gripper_ctrl] = handles.gripper.ctrl_closed if close else handles.gripper.ctrl_open
    still = 0
    k = 0
    for k in range(int(round(max_s / dt))):
        mujoco.mj_step(model, data)
        guard(data, k)
        still = still + 1 if abs(data.qvel[handles.driver_dof]) < still_rad_s else 0
        if (k + 1) * dt >= min_s and still >= 5:
            break
    return (k + 1) * dt
