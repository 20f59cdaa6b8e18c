"""Execute one grasp with the UR5e + 2F-85 on a live scene and measure what happened.

An attempt: plan (:mod:`hggd_sim.robot.planning`: IK along the motion and a kinematic
collision check), then physics: transit to a high waypoint in joint space, straight down
to the pre-grasp, straight along the approach, close the 2F-85 (ctrl 255) until the fingers
stop, lift straight up by ``planning.lift_m``, hold for ``hold_s``. The result is an
:class:`~hggd_sim.robot.measurement.AttemptMeasurement`; the benchmark's success rule
(:mod:`hggd_sim.protocol.success`) turns it into an outcome. The attempt stops at its first
event:

- no grasp of the batch plans: no converged IK (1 mm / 1 degree) or a path in collision;
- a robot geom touches the scene (table, objects) before closing; a finger pad touching an
  object in the last ``touch_tolerance_m`` of the approach is allowed;
- after closing, no object touches both distal finger links;
- during the hold, the object falls out of the fingers (below ``fallen_rise_m`` above its
  start and no longer between them);
- NaN, runaway velocities or a fatal MuJoCo warning (recorded, never raised).

Arm joints are streamed to the position servos at every physics step
(:func:`hggd_sim.robot.trajectory.servo_setpoints`); gravity compensation is a model
option (:func:`hggd_sim.robot.arm.attach_robot`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from hggd_sim.errors import ConfigError, SimulationError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.grippers import default_gripper
from hggd_sim.robot.arm import RobotPlacement
from hggd_sim.robot.handles import RobotHandles
from hggd_sim.robot.ik import ArmIK, IKOptions
from hggd_sim.robot.measurement import AttemptMeasurement
from hggd_sim.robot.motion import ContactWatch, StepGuard, follow, move_gripper, wait
from hggd_sim.robot.planning import (
    GraspPlan,
    PlanningOptions,
    PlanResult,
    geom_label,
    path_collision,
    plan_grasp,
)
from hggd_sim.robot.selection import select_grasp
from hggd_sim.robot.state_checks import (
    Workspace,
    held_object,
    nearest_object,
    on_table,
    removed_objects,
)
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
    """Motion timing and measurement thresholds of an attempt (SI units).

    The benchmark derives ``planning.lift_m``, ``hold_s`` and ``fallen_rise_m`` from its
    success rule (:func:`hggd_sim.protocol.success.execution_options`); the defaults match
    the default rule.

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
        fallen_rise_m: during the hold, an object less than this above its start that is no
            longer between the fingers has fallen out, and the hold stops.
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
    fallen_rise_m: float = 0.05
    validity_every: int = 20

    def __post_init__(self) -> None:
        for name in ("hold_s", "settle_s", "touch_tolerance_m", "fallen_rise_m"):
            if getattr(self, name) < 0:
                raise ConfigError("ExecutionOptions", name, f"must be >= 0, got {getattr(self, name)}")
        if self.fallen_rise_m > self.planning.lift_m:
            raise ConfigError(
                "ExecutionOptions",
                "fallen_rise_m",
                f"{self.fallen_rise_m} m is above the lift ({self.planning.lift_m} m): "
                "every lifted object would count as fallen",
            )


class GraspExecutor:
    """Plans and runs grasps on one scene model (build once per model; it caches the IK).

    Args:
        model: the scene model (robot from :func:`attach_robot`, table, objects).
        placement: the robot placement the model was built with (for ``home_q``).
        options: timing and thresholds.
        gripper: the model of the gripper the model's robot carries (the one passed to
            :func:`attach_robot`; None: the registry's default).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        placement: RobotPlacement | None = None,
        options: ExecutionOptions | None = None,
        gripper: GripperModel | None = None,
    ) -> None:
        gripper = gripper if gripper is not None else default_gripper()
        placement = placement or RobotPlacement()
        options = options or ExecutionOptions()
        self.model = model
        self.options = options
        self.placement = placement
        self.home_q = np.asarray(placement.home_q, dtype=np.float64)
        self.handles = RobotHandles.from_model(model, gripper)
        self.ik = ArmIK(model, self.home_q, options.ik, gripper)
        self._scratch = mujoco.MjData(model)
        self.lead = servo_lead_s(model, self.handles.arm_ctrl)

    # Planning -----------------------------------------------------------------------------

    def plan(
        self, data: mujoco.MjData, T_world_grasp: np.ndarray, width_m: float | None = None
    ) -> PlanResult:
        """IK and the kinematic collision check of one grasp from the current state."""
        q_start = data.qpos[self.handles.arm_qpos].copy()
        opt = self.options.planning
        result = plan_grasp(
            self.ik, T_world_grasp, q_start, self.handles.table_top_z, self.handles.gripper, width_m, opt
        )
        if result.plan is None:
            return result
        p = result.plan
        paths = {"transit": p.transit, "descent": p.descend, "approach": p.approach}
        hit = path_collision(self.model, self._scratch, data, self.handles, paths, opt)
        return PlanResult(None, f"path in collision on the {hit}") if hit else result

    # Execution ----------------------------------------------------------------------------

    def attempt(
        self, data: mujoco.MjData, grasps: Grasps, max_candidates: int | None = None
    ) -> AttemptMeasurement:
        """Select the first executable grasp of a ranked batch and execute it."""
        if len(grasps) == 0:
            return AttemptMeasurement(proposed=0)
        selection = select_grasp(self.model, data, grasps, self, max_candidates)
        if selection.plan is None:
            return AttemptMeasurement(
                proposed=len(grasps),
                plan_failure=f"none of {selection.tried} grasps passed; best: {selection.reasons[0]}",
                object_index=self.nearest(data, grasps.T_world_grasp[0][:3, 3]),
                planning_s=selection.planning_s,
            )
        result = self.run(data, selection.plan)
        return replace(
            result, proposed=len(grasps), planning_s=selection.planning_s, grasp_index=selection.index
        )

    def execute(
        self, data: mujoco.MjData, T_world_grasp: np.ndarray, width_m: float | None = None
    ) -> AttemptMeasurement:
        """Plan and execute one grasp (4, 4) from the current state."""
        start = time.perf_counter()
        result = self.plan(data, T_world_grasp, width_m)
        planning_s = _since(start)
        if result.plan is None:
            return AttemptMeasurement(
                proposed=1,
                plan_failure=result.reason,
                object_index=self.nearest(data, np.asarray(T_world_grasp)[:3, 3]),
                planning_s=planning_s,
            )
        return replace(self.run(data, result.plan), grasp_index=0, planning_s=planning_s)

    def run(self, data: mujoco.MjData, plan: GraspPlan) -> AttemptMeasurement:
        """Run a plan in physics and measure it (one grasp proposed; ``planning_s`` is 0)."""
        h = self.handles
        start, sim_start = time.perf_counter(), data.time
        guard = StepGuard(data, self.options.validity_every)
        present = on_table(data, h, self.options.workspace) & ~removed_objects(self.model, h)
        start_z = data.xpos[h.object_body, 2].copy()
        try:
            measured = self._run(data, plan, guard, start_z)
            guard.check(data)
        except (SimulationError, mujoco.FatalError, FloatingPointError) as error:
            measured = AttemptMeasurement(proposed=1, sim_error=str(error))
        obj = measured.object_index
        finite = np.isfinite(data.xpos[h.object_body]).all(axis=1)
        left = present & finite & ~on_table(data, h, self.options.workspace)
        rise = float(data.xpos[h.object_body[obj], 2] - start_z[obj]) if obj >= 0 else 0.0
        return replace(
            measured,
            left_table=tuple(int(i) for i in np.flatnonzero(left)),
            rise_m=rise if np.isfinite(rise) else 0.0,
            execution_s=_since(start),
            sim_time_s=float(data.time - sim_start),
        )

    def _run(
        self, data: mujoco.MjData, plan: GraspPlan, guard: StepGuard, start_z: np.ndarray
    ) -> AttemptMeasurement:
        opt, h, m = self.options, self.handles, self.model
        centre = plan.T_world_pinch[:3, 3]
        data.ctrl[h.gripper_ctrl] = h.gripper.ctrl_open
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
                contact = f"{name}: {geom_label(m, robot)} hit {geom_label(m, other)}"
                return AttemptMeasurement(proposed=1, object_index=obj, contact=contact)
        wait(m, data, opt.settle_s, guard)
        move_gripper(m, data, h, guard, True, opt.close_min_s, opt.close_max_s, opt.close_still_rad_s)
        obj = held_object(data, h, prefer=self.nearest(data, centre))
        if obj < 0:
            return AttemptMeasurement(proposed=1, object_index=self.nearest(data, centre))
        lift = self.timed(plan.lift, opt.lift_speed_m_s)
        follow(m, data, h, self.setpoints(lift), guard)
        # Hold in 20 ms chunks; stop early once the object has fallen out of the fingers.
        dt = m.opt.timestep
        chunk = max(1, int(round(0.02 / dt)))
        steps = int(np.ceil(opt.hold_s / dt - 1e-9))
        held = AttemptMeasurement(proposed=1, object_index=obj, closed_on_object=True)
        for k in range(0, steps, chunk):
            fallen = data.xpos[h.object_body[obj], 2] < start_z[obj] + opt.fallen_rise_m
            if fallen and held_object(data, h, obj) != obj:
                return replace(held, fell_out=True, hold_ran_s=k * dt)
            mujoco.mj_step(m, data, chunk)
            guard.check(data)
        ran = len(range(0, steps, chunk)) * chunk * dt
        return replace(held, hold_ran_s=ran, held_at_end=held_object(data, h, obj) == obj)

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
) -> AttemptMeasurement:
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
