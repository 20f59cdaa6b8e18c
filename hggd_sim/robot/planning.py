"""Plan the arm motion of one grasp: Cartesian waypoints, IK along them, collision checks.

The motion (pinch-site poses, all with the grasp's orientation):

    start --joint space--> high --line--> pre-grasp --line--> grasp --line--> lift

``pre-grasp`` is ``pregrasp_m`` back along the approach, ``high`` is the pre-grasp raised to
``safe_z_m`` above the table top (or the pre-grasp itself if it is higher; or, when the
raised pose is out of the arm's reach, the pre-grasp itself), ``lift`` is the grasp raised
by ``lift_m``. The lines are solved as IK waypoints every ``waypoint_step_m``,
each seeded with the previous solution, so the arm follows straight lines near the clutter
and only moves in joint space high above it.

A plan is rejected (the attempt is ``unreachable``) when an IK waypoint does not converge,
when the closing fingertips would reach the table (they advance about 13 mm along the
approach while closing: :meth:`~hggd_sim.grasp.gripper.GripperModel.boxes`), or when the robot
touches the scene anywhere on start -> high -> pre-grasp -> grasp in a kinematic check:
configurations sampled along the path are set in a scratch ``MjData`` (a copy of the live
state; the live one is never touched) and ``mj_collision`` is run with the robot geoms'
margin raised to ``clearance_m``. The finger pads may come within the clearance of an
object (they are meant to be close to the target) but not penetrate it.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hggd_sim.errors import ConfigError
from hggd_sim.grasp.frames import flip_symmetric, pinch_pose_from_grasp
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.robot.handles import RobotHandles
from hggd_sim.robot.ik import ArmIK, IKResult

#: The highest lift the planner accepts, metres: a top-down grasp 3 cm above the table top
#: at the workspace centre can be lifted this far at any yaw, and 5 cm higher is out of the
#: arm's reach from there (tests/test_robot_execute.py checks both).
MAX_LIFT_M = 0.50


@dataclass(frozen=True)
class PlanningOptions:
    """Geometry of the grasp motion and of its checks (metres, radians).

    Attributes:
        pregrasp_m: pre-grasp distance back along the approach.
        lift_m: lift height above the grasp, in (0, ``MAX_LIFT_M``].
        safe_z_m: height of the transit waypoint above the table top.
        waypoint_step_m: IK waypoint spacing on the straight lines.
        check_step_m: spacing of the collision-checked configurations on the lines.
        check_step_rad: joint-space spacing of the checked configurations on the transit.
        clearance_m: robot geoms (pads excepted) must stay this far from the scene.
        fingertip_clearance_m: the closing fingertips must stay this far above the table.
        closing_margin_m: the fingers are assumed to close to (grasp width - this margin).
    """

    pregrasp_m: float = 0.10
    lift_m: float = 0.13
    safe_z_m: float = 0.28
    waypoint_step_m: float = 0.02
    check_step_m: float = 0.005
    check_step_rad: float = 0.05
    clearance_m: float = 0.002
    fingertip_clearance_m: float = 0.002
    closing_margin_m: float = 0.01

    def __post_init__(self) -> None:
        if not 0.0 < self.lift_m <= MAX_LIFT_M:
            problem = f"must lie in (0, {MAX_LIFT_M}] m (MAX_LIFT_M), got {self.lift_m}"
            raise ConfigError("PlanningOptions", "lift_m", problem)


@dataclass(frozen=True)
class GraspPlan:
    """Joint paths of one grasp, each (K, 6) radians from its first to its last waypoint.

    Attributes:
        T_world_grasp: (4, 4) the grasp as executed (possibly its symmetric twin).
        T_world_pinch: (4, 4) pinch-site pose at the grasp.
        transit, descend, approach, lift: start -> high, high -> pre-grasp,
            pre-grasp -> grasp, grasp -> lift.
        approach_m: length of the approach line.
        ik: the IK result at the grasp waypoint.
    """

    T_world_grasp: np.ndarray
    T_world_pinch: np.ndarray
    transit: np.ndarray
    descend: np.ndarray
    approach: np.ndarray
    lift: np.ndarray
    approach_m: float
    ik: IKResult


@dataclass(frozen=True)
class PlanResult:
    """A plan, or why there is none (``reason`` is empty when ``plan`` is set)."""

    plan: GraspPlan | None
    reason: str


def plan_grasp(
    ik: ArmIK,
    T_world_grasp: np.ndarray,
    q_start: np.ndarray,
    table_top_z: float,
    gripper: GripperModel,
    width_m: float | None = None,
    options: PlanningOptions = PlanningOptions(),
) -> PlanResult:
    """IK for the whole motion of a grasp (no scene collision check; see :func:`path_collision`).

    The grasp and its symmetric twin (rotated by pi about the approach) are both tried, the
    one needing the smaller wrist turn from ``q_start`` first.
    """
    T_world_grasp = np.asarray(T_world_grasp, dtype=np.float64)
    twins = [T_world_grasp, flip_symmetric(T_world_grasp)]
    x_now = ik.forward(q_start)[:3, 0]
    twins.sort(key=lambda T: -float(pinch_pose_from_grasp(T)[:3, 0] @ x_now))
    reason = ""
    for T in twins:
        result = _plan_one(ik, T, q_start, table_top_z, gripper, width_m, options)
        if result.plan is not None:
            return result
        reason = reason or result.reason
    return PlanResult(None, reason)


def _plan_one(
    ik: ArmIK,
    T_world_grasp: np.ndarray,
    q_start: np.ndarray,
    table_top_z: float,
    gripper: GripperModel,
    width_m: float | None,
    options: PlanningOptions,
) -> PlanResult:
    clearance = fingertip_table_clearance(T_world_grasp, table_top_z, gripper, width_m, options)
    if clearance < options.fingertip_clearance_m:
        return PlanResult(None, f"closing fingertips {1000 * clearance:.1f} mm above the table")
    grasp = pinch_pose_from_grasp(T_world_grasp)
    pre = grasp.copy()
    pre[:3, 3] -= options.pregrasp_m * grasp[:3, 2]
    high = pre.copy()
    high[2, 3] = max(pre[2, 3], table_top_z + options.safe_z_m)
    result, failed = _plan_via(ik, T_world_grasp, grasp, pre, high, q_start, options)
    if failed == "high" and high[2, 3] > pre[2, 3]:
        # Raised to the safe height, the pre-grasp can be out of the arm's reach where the
        # pre-grasp itself is not (far grasps): transit straight to the pre-grasp. The path
        # check covers the transit all the same.
        low, _ = _plan_via(ik, T_world_grasp, grasp, pre, pre, q_start, options)
        if low.plan is not None:
            return low
    return result


def _plan_via(
    ik: ArmIK,
    T_world_grasp: np.ndarray,
    grasp: np.ndarray,
    pre: np.ndarray,
    high: np.ndarray,
    q_start: np.ndarray,
    options: PlanningOptions,
) -> tuple[PlanResult, str]:
    """IK of start -> high -> pre-grasp -> grasp -> lift (pinch-site poses given), and the
    segment whose IK failed ("" for a plan)."""
    lift = grasp.copy()
    lift[2, 3] += options.lift_m
    step = options.waypoint_step_m
    segments = {
        "high": high[None],
        "pre-grasp": line_poses(high, pre, step)[1:],
        "grasp": line_poses(pre, grasp, step)[1:],
        "lift": line_poses(grasp, lift, step)[1:],
    }
    q = np.asarray(q_start, dtype=np.float64)
    paths: dict[str, np.ndarray] = {}
    grasp_ik: IKResult | None = None
    for name, poses in segments.items():
        results = ik.solve_path(poses, q)
        if len(results) < len(poses) or not results[-1].converged:
            last = results[-1]
            reason = (
                f"IK did not converge at the {name} waypoint "
                f"({1000 * last.pos_err_m:.1f} mm, {np.rad2deg(last.rot_err_rad):.1f} deg)"
            )
            return PlanResult(None, reason), name
        paths[name] = np.array([q, *[r.q for r in results]])
        if name == "grasp":
            grasp_ik = results[-1]
        q = paths[name][-1]
    assert grasp_ik is not None
    plan = GraspPlan(
        T_world_grasp=T_world_grasp,
        T_world_pinch=grasp,
        transit=paths["high"],
        descend=paths["pre-grasp"],
        approach=paths["grasp"],
        lift=paths["lift"],
        approach_m=options.pregrasp_m,
        ik=grasp_ik,
    )
    return PlanResult(plan, ""), ""


def fingertip_table_clearance(
    T_world_grasp: np.ndarray,
    table_top_z: float,
    gripper: GripperModel,
    width_m: float | None = None,
    options: PlanningOptions = PlanningOptions(),
) -> float:
    """Lowest height above the table reached by the gripper boxes while closing, metres.

    The fingers are assumed to close from fully open to ``width_m - closing_margin_m`` (to
    zero when ``width_m`` is None).
    """
    end = 0.0 if width_m is None else max(0.0, width_m - options.closing_margin_m)
    widths = np.linspace(gripper.max_gap_m, min(end, gripper.max_gap_m), 6)
    corners = gripper.boxes(widths).corners().reshape(-1, 3)
    z = corners @ T_world_grasp[2, :3] + T_world_grasp[2, 3]
    return float(z.min() - table_top_z)


def path_collision(
    model: mujoco.MjModel,
    scratch: mujoco.MjData,
    live: mujoco.MjData,
    handles: RobotHandles,
    paths: dict[str, np.ndarray],
    options: PlanningOptions = PlanningOptions(),
) -> str:
    """First robot-scene contact along named joint paths (each (K, 6)), or "" if none.

    The first path is a joint-space move (checked every ``check_step_rad``), the others
    are IK lines (checked every ``check_step_m``). The first configuration of the first
    path (the current one) is not checked.

    ``scratch`` is overwritten with the live state and the sampled configurations;
    ``live`` is only read. The robot geoms' margins are raised during the check and
    restored before returning.
    """
    robot = np.flatnonzero(handles.robot_geom)
    margin = model.geom_margin[robot].copy()
    model.geom_margin[robot] = np.maximum(margin, options.clearance_m)
    try:
        mujoco.mj_copyData(scratch, model, live)
        for path, q in _check_configurations(paths, options):
            scratch.qpos[handles.arm_qpos] = q
            mujoco.mj_kinematics(model, scratch)
            mujoco.mj_collision(model, scratch)
            hit = _offending_contact(model, scratch, handles, options)
            if hit:
                return f"{path}: {hit}"
        return ""
    finally:
        model.geom_margin[robot] = margin


def _check_configurations(paths: dict[str, np.ndarray], options: PlanningOptions):
    """(label, q) along the paths: the transit by joint step, the lines by Cartesian step."""
    for k, (label, path) in enumerate(paths.items()):
        for a, b in zip(path[:-1], path[1:], strict=True):
            if k == 0:
                n = int(np.ceil(np.abs(b - a).max() / options.check_step_rad))
            else:
                n = int(np.ceil(options.waypoint_step_m / options.check_step_m))
            for u in np.linspace(0.0, 1.0, max(n, 1) + 1)[1:]:
                yield label, (1.0 - u) * a + u * b


def _offending_contact(
    model: mujoco.MjModel, data: mujoco.MjData, handles: RobotHandles, options: PlanningOptions
) -> str:
    for c in range(data.ncon):
        g1, g2 = data.contact.geom[c]
        r1, r2 = handles.robot_geom[g1], handles.robot_geom[g2]
        if r1 == r2:
            continue
        robot, other = (g1, g2) if r1 else (g2, g1)
        dist = data.contact.dist[c]
        pad_near_object = handles.pad_geom[robot] and handles.geom_object[other] >= 0
        if dist < 0.0 or (dist < options.clearance_m and not pad_near_object):
            pair = f"{geom_label(model, robot)} - {geom_label(model, other)}"
            return f"{pair} ({1000 * dist:.1f} mm)"
    return ""


def geom_label(model: mujoco.MjModel, g: int) -> str:
    """A geom's name, or its body's name for an unnamed geom."""
    return model.geom(g).name or model.body(model.geom_bodyid[g]).name


def line_poses(T_a: np.ndarray, T_b: np.ndarray, step_m: float) -> np.ndarray:
    """(K, 4, 4) poses from T_a to T_b (both included) with T_b's orientation, <= step_m apart."""
    n = max(1, int(np.ceil(np.linalg.norm(T_b[:3, 3] - T_a[:3, 3]) / step_m)))
    poses = np.repeat(T_b[None], n + 1, axis=0)
    u = np.linspace(0.0, 1.0, n + 1)[:, None]
    poses[:, :3, 3] = (1.0 - u) * T_a[:3, 3] + u * T_b[:3, 3]
    return poses
