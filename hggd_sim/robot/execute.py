"""Execute one grasp with the UR5e + 2F-85 on a live scene and classify the outcome.

An attempt: plan (:mod:`hggd_sim.robot.planning`: IK along the motion and a kinematic
collision check), then physics: transit to a high waypoint in joint space, straight down
to the pre-grasp, straight along the approach, close the 2F-85 (ctrl 255) until the fingers
stop, lift straight up, hold, and classify into exactly one :class:`Outcome`:

- ``unreachable``: no converged IK (1 mm / 1 degree) or a planned path in collision;
- ``collision``: a robot geom touched the scene (table, objects) before closing; a finger
  pad touching an object in the last ``touch_tolerance_m`` of the approach is allowed;
- ``empty``: after closing, no object touches both distal finger links;
- ``slipped``: an object was between the fingers after closing but not after the hold;
- ``success``: the object rose at least ``success_rise_m`` and is still between the fingers;
- ``sim_error``: NaN, runaway velocities or a fatal MuJoCo warning; never raised.

Arm joints are streamed to the position servos at every physics step
(:func:`hggd_sim.robot.trajectory.servo_setpoints`); gravity compensation is a model
option (:func:`hggd_sim.robot.model.attach_robot`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from hggd_sim.errors import ConfigError, SimulationError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.robot.handles import RobotHandles
from hggd_sim.robot.ik import ArmIK, IKOptions
from hggd_sim.robot.model import GRIPPER_OPEN, RobotPlacement
from hggd_sim.robot.motion import ContactWatch, StepGuard, follow, move_gripper, wait
from hggd_sim.robot.outcomes import (
    Workspace,
    held_object,
    nearest_object,
    on_table,
    removed_objects,
)
from hggd_sim.robot.planning import (
    GraspPlan,
    PlanningOptions,
    PlanResult,
    geom_label,
    path_collision,
    plan_grasp,
)
from hggd_sim.robot.selection import select_grasp
from hggd_sim.robot.trajectory import (
    MIN_JERK_PEAK_RATE,
    JointTrajectory,
    arm_inertia_over_kp,
    min_jerk,
    plan_trajectory,
    servo_lead_s,
    servo_setpoints,
)


@dataclass(frozen=True)
class ExecutionOptions:
    """Motion timing and outcome thresholds of an attempt (SI units).

    Attributes:
        planning, ik, workspace: see their classes.
        transit_speed_rad_s: peak joint speed of the joint-space transit.
        descend_speed_m_s, approach_speed_m_s, lift_speed_m_s: peak pinch-site speeds on
            the high -> pre-grasp, pre-grasp -> grasp and grasp -> lift lines.
        line_joint_speed_rad_s: peak joint speed on the lines.
        settle_s: wait at the grasp before closing.
        close_min_s, close_max_s: bounds on the closing time.
        close_still_rad_s: the fingers have stopped once the driver joint is slower.
        hold_s: hold time after the lift.
        touch_tolerance_m: end of the approach in which pad-object contacts are allowed.
        success_rise_m: rise of the object that counts as lifted.
        validity_every: physics steps between NaN / warning checks.
    """

    planning: PlanningOptions = field(default_factory=PlanningOptions)
    ik: IKOptions = field(default_factory=IKOptions)
    workspace: Workspace = field(default_factory=Workspace)
    transit_speed_rad_s: float = 2.5
    descend_speed_m_s: float = 0.5
    approach_speed_m_s: float = 0.3
    lift_speed_m_s: float = 0.3
    line_joint_speed_rad_s: float = 2.0
    settle_s: float = 0.04
    close_min_s: float = 0.1
    close_max_s: float = 0.8
    close_still_rad_s: float = 0.05
    hold_s: float = 1.0
    touch_tolerance_m: float = 0.01
    success_rise_m: float = 0.10
    validity_every: int = 20

    def __post_init__(self) -> None:
        # An object slides a few millimetres in the grip while lifting.
        if self.planning.lift_m < self.success_rise_m + 0.02:
            raise ConfigError(
                "ExecutionOptions",
                "planning.lift_m",
                f"the lift ({self.planning.lift_m} m) must exceed success_rise_m "
                f"({self.success_rise_m} m) by at least 0.02 m, or no grasp can succeed",
            )
        for name in ("hold_s", "settle_s", "touch_tolerance_m"):
            if getattr(self, name) < 0:
                raise ConfigError("ExecutionOptions", name, "must be >= 0")


@dataclass(frozen=True)
class ExecutionResult:
    """What one attempt did.

    Attributes:
        outcome: the one outcome of the attempt.
        object_index: the object involved: the one between the fingers, the one struck, or
            the one nearest the grasp centre; -1 if the scene has none.
        planning_s: wall time of grasp selection, IK and collision checks.
        execution_s: wall time of the physics.
        knocked_off: objects on the table before the attempt and off it after.
        grasp_index: index of the executed grasp in its batch (-1 if none or unknown).
        sim_time_s: simulated time of the attempt.
        rise_m: how far the involved object rose (0 if it was not lifted).
        detail: why, in words (the failing IK waypoint, the contact pair, ...).
    """

    outcome: Outcome
    object_index: int
    planning_s: float
    execution_s: float
    knocked_off: tuple[int, ...]
    grasp_index: int = -1
    sim_time_s: float = 0.0
    rise_m: float = 0.0
    detail: str = ""


class GraspExecutor:
    """Plans and runs grasps on one scene model (build once per model; it caches the IK).

    Args:
        model: the scene model (robot from :func:`attach_robot`, table, objects).
        placement: the robot placement the model was built with (for ``home_q``).
        options: timing and thresholds.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        placement: RobotPlacement | None = None,
        options: ExecutionOptions | None = None,
    ) -> None:
        placement = placement or RobotPlacement()
        options = options or ExecutionOptions()
        self.model = model
        self.options = options
        self.placement = placement
        self.home_q = np.asarray(placement.home_q, dtype=np.float64)
        self.handles = RobotHandles.from_model(model)
        self.ik = ArmIK(model, self.home_q, options.ik)
        self._scratch = mujoco.MjData(model)
        self.lead = servo_lead_s(model, self.handles.arm_ctrl)

    # Planning -----------------------------------------------------------------------------

    def plan(
        self, data: mujoco.MjData, T_world_grasp: np.ndarray, width_m: float | None = None
    ) -> PlanResult:
        """IK and the kinematic collision check of one grasp from the current state."""
        q_start = data.qpos[self.handles.arm_qpos].copy()
        opt = self.options.planning
        result = plan_grasp(self.ik, T_world_grasp, q_start, self.handles.table_top_z, width_m, opt)
        if result.plan is None:
            return result
        p = result.plan
        paths = {"transit": p.transit, "descent": p.descend, "approach": p.approach}
        hit = path_collision(self.model, self._scratch, data, self.handles, paths, opt)
        return PlanResult(None, f"path in collision on the {hit}") if hit else result

    # Execution ----------------------------------------------------------------------------

    def attempt(
        self, data: mujoco.MjData, grasps: Grasps, max_candidates: int | None = None
    ) -> ExecutionResult:
        """Select the first executable grasp of a ranked batch and execute it."""
        if len(grasps) == 0:
            return ExecutionResult(Outcome.NO_GRASP, -1, 0.0, 0.0, (), detail="no grasps")
        selection = select_grasp(self.model, data, grasps, self, max_candidates)
        if selection.plan is None:
            obj = self.nearest(data, grasps.T_world_grasp[0][:3, 3])
            detail = f"none of {selection.tried} grasps passed; best: {selection.reasons[0]}"
            return ExecutionResult(Outcome.UNREACHABLE, obj, selection.planning_s, 0.0, (), detail=detail)
        result = self.run(data, selection.plan)
        return replace(result, planning_s=selection.planning_s, grasp_index=selection.index)

    def execute(
        self, data: mujoco.MjData, T_world_grasp: np.ndarray, width_m: float | None = None
    ) -> ExecutionResult:
        """Plan and execute one grasp (4, 4) from the current state."""
        start = time.perf_counter()
        result = self.plan(data, T_world_grasp, width_m)
        planning_s = _since(start)
        if result.plan is None:
            obj = self.nearest(data, np.asarray(T_world_grasp)[:3, 3])
            detail = result.reason
            return ExecutionResult(Outcome.UNREACHABLE, obj, planning_s, 0.0, (), detail=detail)
        return replace(self.run(data, result.plan), planning_s=planning_s)

    def run(self, data: mujoco.MjData, plan: GraspPlan) -> ExecutionResult:
        """Run a plan in physics and classify the outcome (``planning_s`` is left 0)."""
        h = self.handles
        start, sim_start = time.perf_counter(), data.time
        guard = StepGuard(data, self.options.validity_every)
        present = on_table(data, h, self.options.workspace) & ~removed_objects(self.model, h)
        start_z = data.xpos[h.object_body, 2].copy()
        try:
            outcome, obj, detail = self._run(data, plan, guard, start_z)
            guard.check(data)
        except (SimulationError, mujoco.FatalError, FloatingPointError) as error:
            outcome, obj, detail = Outcome.SIM_ERROR, -1, str(error)
        finite = np.isfinite(data.xpos[h.object_body]).all(axis=1)
        knocked = present & finite & ~on_table(data, h, self.options.workspace)
        if outcome == Outcome.SUCCESS:
            knocked[obj] = False
        rise = float(data.xpos[h.object_body[obj], 2] - start_z[obj]) if obj >= 0 else 0.0
        return ExecutionResult(
            outcome=outcome,
            object_index=obj,
            planning_s=0.0,
            execution_s=_since(start),
            knocked_off=tuple(int(i) for i in np.flatnonzero(knocked)),
            sim_time_s=float(data.time - sim_start),
            rise_m=rise if np.isfinite(rise) else 0.0,
            detail=detail,
        )

    def _run(
        self, data: mujoco.MjData, plan: GraspPlan, guard: StepGuard, start_z: np.ndarray
    ) -> tuple[Outcome, int, str]:
        opt, h, m = self.options, self.handles, self.model
        centre = plan.T_world_pinch[:3, 3]
        data.ctrl[h.gripper_ctrl] = GRIPPER_OPEN
        segments = [
            ("transit", self.timed(plan.transit, None, opt.transit_speed_rad_s), None),
            ("descent", self.timed(plan.descend, opt.descend_speed_m_s), None),
            ("approach", self.timed(plan.approach, opt.approach_speed_m_s), plan.approach_m),
        ]
        for name, trajectory, length_m in segments:
            watch = ContactWatch()
            if length_m is not None:
                t_touch = _time_at_fraction(trajectory, 1.0 - opt.touch_tolerance_m / length_m)
                watch = ContactWatch(int(t_touch / m.opt.timestep))
            setpoints = self.setpoints(trajectory)
            hit = follow(m, data, h, setpoints, guard, watch)
            if hit is not None:
                robot, other = hit
                obj = int(h.geom_object[other])
                obj = obj if obj >= 0 else self.nearest(data, centre)
                return (
                    Outcome.COLLISION,
                    obj,
                    f"{name}: {geom_label(m, robot)} hit {geom_label(m, other)}",
                )
        wait(m, data, opt.settle_s, guard)
        move_gripper(m, data, h, guard, True, opt.close_min_s, opt.close_max_s, opt.close_still_rad_s)
        obj = held_object(data, h, prefer=self.nearest(data, centre))
        if obj < 0:
            return Outcome.EMPTY, self.nearest(data, centre), "no object between the fingers"
        lift = self.timed(plan.lift, opt.lift_speed_m_s)
        follow(m, data, h, self.setpoints(lift), guard)
        # Hold in 20 ms chunks; stop early once the object has fallen out of the fingers.
        chunk = max(1, int(round(0.02 / m.opt.timestep)))
        for k in range(0, int(round(opt.hold_s / m.opt.timestep)), chunk):
            dropped = data.xpos[h.object_body[obj], 2] < start_z[obj] + 0.5 * opt.success_rise_m
            if dropped and held_object(data, h, obj) != obj:
                when = f"after {k * m.opt.timestep:.2f} s of the hold" if k else "in the lift"
                return Outcome.SLIPPED, obj, f"lost {when}"
            mujoco.mj_step(m, data, chunk)
            guard.check(data)
        rise = data.xpos[h.object_body[obj], 2] - start_z[obj]
        held = held_object(data, h, obj) == obj
        if held and rise >= opt.success_rise_m:
            return Outcome.SUCCESS, obj, ""
        return Outcome.SLIPPED, obj, f"rose {1000 * rise:.0f} mm, between the fingers: {held}"

    def timed(
        self, path: np.ndarray, speed_m_s: float | None, joint_speed: float | None = None
    ) -> JointTrajectory:
        """A min-jerk trajectory along a joint path (K, 6).

        Args:
            speed_m_s: peak straight-line speed of the pinch site (None: no Cartesian limit).
            joint_speed: peak joint speed (default ``line_joint_speed_rad_s``).
        """
        min_duration = 0.0
        if speed_m_s is not None:
            a, b = (self.ik.forward(q)[:3, 3] for q in (path[0], path[-1]))
            min_duration = MIN_JERK_PEAK_RATE * float(np.linalg.norm(b - a)) / speed_m_s
        speed = joint_speed or self.options.line_joint_speed_rad_s
        return plan_trajectory(path, speed, min_duration)

    def setpoints(self, trajectory: JointTrajectory) -> np.ndarray:
        """(N, 6) servo commands of a trajectory, with velocity and acceleration feed-forward.

        The inertia is taken once, at the middle waypoint of the trajectory.
        """
        h = self.handles
        q_mid = trajectory.q_knots[len(trajectory.q_knots) // 2]
        inertia = arm_inertia_over_kp(self.model, self._scratch, h.arm_qpos, h.arm_dof, h.arm_ctrl, q_mid)
        return servo_setpoints(trajectory, self.model.opt.timestep, self.lead, inertia)

    def nearest(self, data: mujoco.MjData, point: np.ndarray) -> int:
        """The object still in the scene nearest ``point`` (3,), or -1."""
        candidates = ~removed_objects(self.model, self.handles)
        return nearest_object(data, self.handles, point, candidates)


def execute_grasp(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    T_world_grasp: np.ndarray,
    width_m: float | None = None,
    executor: GraspExecutor | None = None,
) -> ExecutionResult:
    """Plan and execute one grasp (4, 4) on the live ``model``/``data``.

    Pass an ``executor`` built for ``model`` to reuse its IK model across calls.
    """
    return executor_for(model, executor).execute(data, T_world_grasp, width_m)


def executor_for(model: mujoco.MjModel, executor: GraspExecutor | None) -> GraspExecutor:
    """``executor`` after checking it was built for ``model``, or a new one."""
    if executor is None:
        return GraspExecutor(model)
    if executor.model is not model:
        raise ValueError("the executor was built for a different model")
    return executor


def _time_at_fraction(trajectory: JointTrajectory, fraction: float) -> float:
    """Time at which the min-jerk scaling reaches ``fraction`` of the path."""
    u = np.linspace(0.0, 1.0, 1001)
    s = min_jerk(u)[0]
    return float(np.interp(fraction, s, u) * trajectory.duration_s)


def _since(start: float) -> float:
    return time.perf_counter() - start
