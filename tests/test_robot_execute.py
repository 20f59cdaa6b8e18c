"""Executing grasps on a live scene (hggd_sim.robot.execute, planning, reset): what the
executor measures, and the outcome the default success rule gives it."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hggd_sim.errors import ConfigError
from hggd_sim.grasp.frames import pinch_pose_from_grasp, top_down_grasp
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.success import SuccessRule
from hggd_sim.robot.box_scene import BoxSpec, box_scene
from hggd_sim.robot.execute import ExecutionOptions, GraspExecutor, execute_grasp
from hggd_sim.robot.measurement import AttemptMeasurement
from hggd_sim.robot.planning import MAX_LIFT_M, PlanningOptions, line_poses
from hggd_sim.robot.reset import remove_object, return_home
from hggd_sim.robot.selection import select_grasp
from hggd_sim.robot.state_checks import objects_between_fingers
from hggd_sim.scene.parking import is_parked

BOX = BoxSpec(half_size_m=(0.025, 0.025, 0.04), mass_kg=0.15, friction=1.0)
CUBE = BoxSpec(half_size_m=(0.02, 0.02, 0.02), xy_m=(-0.15, 0.15))


GOOD = top_down_grasp((0.0, 0.0, 0.06), yaw=0.3)  # 2 cm below the box top
BESIDE = top_down_grasp((0.12, 0.0, 0.05))  # on the table, 12 cm from the box
FAR = top_down_grasp((2.0, 0.0, 0.05))
IN_TABLE = top_down_grasp((0.1, -0.1, -0.01))


@pytest.fixture(scope="module")
def scene():
    model, data = box_scene([BOX, CUBE])
    return model, data, GraspExecutor(model)


@pytest.fixture()
def data(scene) -> mujoco.MjData:
    """A fresh copy of the settled scene for each test."""
    model, settled, _ = scene
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, settled)
    return data


def box_pos(executor: GraspExecutor, data: mujoco.MjData, i: int = 0) -> np.ndarray:
    return data.xpos[executor.handles.object_body[i]].copy()


def outcome(result: AttemptMeasurement) -> Outcome:
    """The outcome of a measured attempt under the default success rule."""
    return SuccessRule().classify(result).outcome


def test_top_down_grasp_lifts_the_box(scene, data) -> None:
    _, _, ex = scene
    start = box_pos(ex, data)
    result = ex.execute(data, GOOD, width_m=0.05)
    assert outcome(result) == Outcome.SUCCESS, result
    assert result.object_index == 0 and result.grasp_index == 0 and result.proposed == 1
    assert result.closed_on_object and result.held_at_end and not result.fell_out
    assert result.hold_ran_s == pytest.approx(ex.options.hold_s)
    end = box_pos(ex, data)
    assert end[2] - start[2] >= 0.10
    assert end[2] - start[2] <= ex.options.planning.lift_m + 0.005  # lifted by the plan's lift
    assert result.rise_m == pytest.approx(end[2] - start[2])
    assert np.linalg.norm(end[:2] - GOOD[:2, 3]) < 0.01  # lifted straight up
    assert objects_between_fingers(data, ex.handles) == [0]
    assert result.left_table == ()
    assert result.sim_time_s > ex.options.hold_s
    assert result.planning_s > 0 and result.execution_s > 0


def test_grasp_beside_the_box_closes_on_air(scene, data) -> None:
    _, _, ex = scene
    start = box_pos(ex, data)
    result = ex.execute(data, BESIDE, width_m=0.05)
    assert outcome(result) == Outcome.EMPTY
    assert not result.closed_on_object and result.contact == "" and result.hold_ran_s == 0.0
    assert result.object_index == 0  # the nearest object
    assert np.linalg.norm(box_pos(ex, data) - start) < 1e-3
    assert objects_between_fingers(data, ex.handles) == []


def test_far_grasp_is_unreachable_and_leaves_the_state_alone(scene, data) -> None:
    model, _, ex = scene
    before = (data.qpos.copy(), data.qvel.copy(), data.ctrl.copy(), data.time)
    result = ex.execute(data, FAR, width_m=0.05)
    assert outcome(result) == Outcome.UNREACHABLE and not result.ran_physics
    assert "IK did not converge" in result.plan_failure
    assert result.execution_s == 0.0 and result.sim_time_s == 0.0
    np.testing.assert_array_equal(data.qpos, before[0])
    np.testing.assert_array_equal(data.qvel, before[1])
    np.testing.assert_array_equal(data.ctrl, before[2])
    assert data.time == before[3]


def test_the_default_workspace_is_reached_straight_down_and_seen(scene, data) -> None:
    """Vertices and edge middles of the detectors' default workspace polygon, 3 cm above the
    table: the arm reaches them straight down at every yaw and the default camera sees them;
    10 cm past its far (+x) edge it reaches none (the map: experiments/reach_map.py)."""
    from hggd_sim.detectors.filters import ExecutionLimits
    from hggd_sim.grasp.codec import project
    from hggd_sim.render.camera import CameraSpec
    from hggd_sim.transforms import apply, invert

    vertices, camera = np.asarray(ExecutionLimits().workspace_xy_m), CameraSpec()
    _, _, ex = scene
    yaws = np.radians([0.0, 45.0, 90.0, 135.0])
    checked = np.concatenate([vertices, 0.5 * (vertices + np.roll(vertices, -1, axis=0))])
    for xy in checked:
        for yaw in yaws:
            plan = ex.plan(data, top_down_grasp((*xy, 0.03), yaw), 0.05)
            assert plan.plan is not None, (xy, yaw, plan.reason)
    on_table = np.column_stack([checked, np.zeros(len(checked))])
    u, v = project(apply(invert(camera.T_world_camera()), on_table), camera.K)
    assert np.all((u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)), (u, v)
    beyond = (vertices[:, 0].max() + 0.1, 0.0, 0.03)
    assert all(ex.plan(data, top_down_grasp(beyond, yaw), 0.05).plan is None for yaw in yaws)


def test_a_pre_grasp_out_of_reach_when_raised_is_reached_directly(scene, data) -> None:
    _, _, ex = scene
    grasp = top_down_grasp((0.25, 0.0, 0.05))  # 87 cm from the base
    opt = ex.options.planning
    pinch = pinch_pose_from_grasp(grasp)
    pre = pinch.copy()
    pre[:3, 3] -= opt.pregrasp_m * pinch[:3, 2]
    high = pre.copy()
    high[2, 3] = ex.handles.table_top_z + opt.safe_z_m
    q0 = data.qpos[ex.handles.arm_qpos].copy()
    assert not ex.ik.solve(high, q0).converged  # raised to the safe height: out of reach
    result = ex.plan(data, grasp, 0.05)
    assert result.plan is not None, result.reason
    # The transit ends at the pre-grasp itself, and the descent stays there.
    np.testing.assert_allclose(ex.ik.forward(result.plan.transit[-1])[:3, 3], pre[:3, 3], atol=1e-3)
    np.testing.assert_allclose(ex.ik.forward(result.plan.descend[-1])[:3, 3], pre[:3, 3], atol=1e-3)
    # Beyond reach even low, the failure still names the transit waypoint.
    assert "high waypoint" in ex.plan(data, top_down_grasp((0.3, 0.0, 0.05)), 0.05).reason


def test_grasp_through_the_table_is_rejected(scene, data) -> None:
    _, _, ex = scene
    result = ex.execute(data, IN_TABLE, width_m=0.05)
    assert outcome(result) == Outcome.UNREACHABLE
    assert "fingertips" in result.plan_failure


def test_kinematic_check_catches_the_table_and_restores_margins(scene, data) -> None:
    """With the fingertip check off, the open fingers reach the table on the approach."""
    model, _, _ = scene
    options = ExecutionOptions(planning=PlanningOptions(fingertip_clearance_m=-1.0))
    ex = GraspExecutor(model, options=options)
    margins = model.geom_margin.copy()
    qpos = data.qpos.copy()
    result = ex.plan(data, top_down_grasp((0.1, -0.1, 0.0)), width_m=0.05)
    assert result.plan is None
    assert "approach" in result.reason and "table" in result.reason
    np.testing.assert_array_equal(model.geom_margin, margins)
    np.testing.assert_array_equal(data.qpos, qpos)
    # 1 cm higher the open fingertips clear the table: the plan passes.
    assert ex.plan(data, top_down_grasp((0.1, -0.1, 0.01)), width_m=0.05).plan is not None


def test_kinematic_check_catches_an_object_in_the_path(scene, data) -> None:
    _, _, ex = scene
    # Closing across the box's 5 cm side is fine; a pad landing on top of the box is not.
    assert ex.plan(data, GOOD, 0.05).plan is not None
    result = ex.plan(data, top_down_grasp((0.0, 0.04, 0.06), yaw=np.pi / 2), 0.05)
    assert result.plan is None and "object_00" in result.reason


def test_contact_during_the_approach_is_a_collision(scene, data) -> None:
    """A plan made with the box elsewhere, then executed with the box in the way."""
    model, _, ex = scene
    target = top_down_grasp((0.1, 0.1, 0.06))
    plan = ex.plan(data, target, 0.05).plan
    assert plan is not None
    adr = ex.handles.object_qpos[0]
    data.qpos[adr : adr + 2] = (0.1 + 0.045, 0.1)  # under the finger at x = +4.7 cm
    mujoco.mj_forward(model, data)
    result = ex.run(data, plan)
    assert outcome(result) == Outcome.COLLISION
    assert result.object_index == 0 and not result.closed_on_object
    assert result.contact.startswith("approach") and "object_00" in result.contact


def test_select_grasp_takes_the_first_executable_in_rank_order(scene, data) -> None:
    model, _, ex = scene
    T = np.stack([FAR, IN_TABLE, GOOD, BESIDE])
    grasps = Grasps(T, np.full(4, 0.05), np.array([0.9, 0.8, 0.7, 0.6]))
    selection = select_grasp(model, data, grasps, executor=ex)
    assert selection.index == 2 and selection.tried == 3
    assert "IK" in selection.reasons[0] and "fingertips" in selection.reasons[1]
    result = ex.attempt(data, grasps)
    assert outcome(result) == Outcome.SUCCESS and result.grasp_index == 2
    assert result.proposed == 4 and result.planning_s > 0


def test_attempt_without_an_executable_grasp(scene, data) -> None:
    _, _, ex = scene
    grasps = Grasps(np.stack([FAR, IN_TABLE]), np.full(2, 0.05), np.array([1.0, 0.5]))
    result = ex.attempt(data, grasps)
    assert outcome(result) == Outcome.UNREACHABLE and result.grasp_index == -1
    assert result.plan_failure.startswith("none of 2 grasps passed; best: IK")
    assert result.execution_s == 0.0
    nothing = ex.attempt(data, Grasps.empty())
    assert nothing.proposed == 0 and outcome(nothing) == Outcome.NO_GRASP


def test_object_thrown_off_the_table_is_recorded(scene, data) -> None:
    _, _, ex = scene
    dof = ex.handles.object_dof[1]
    data.qvel[dof : dof + 3] = (-2.0, 2.0, 1.0)  # the cube flies off the table
    result = ex.execute(data, GOOD, width_m=0.05)
    assert outcome(result) == Outcome.SUCCESS
    assert result.left_table == (1,)


def test_an_object_leaving_the_table_while_the_arm_returns_is_found(scene, data) -> None:
    from hggd_sim.protocol.stepper import off_table

    _, _, ex = scene
    active = np.array([True, True])
    assert off_table(data, active, ex) == []
    dof = ex.handles.object_dof[1]
    data.qvel[dof : dof + 3] = (-1.5, 1.5, 0.5)  # the cube is still moving after an attempt
    assert off_table(data, active, ex) == []
    assert return_home(ex, data)  # it leaves the table meanwhile
    assert off_table(data, active, ex) == [1]
    assert off_table(data, np.array([True, False]), ex) == []  # already taken out


@pytest.fixture()
def mujoco_warnings() -> list[str]:
    """Collect MuJoCo's warnings instead of printing them and appending to MUJOCO_LOG.TXT."""
    caught: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(caught.append)
    yield caught
    mujoco.set_mju_user_warning(previous)


def test_nan_state_is_a_sim_error_not_an_exception(scene, data, mujoco_warnings) -> None:
    model, _, ex = scene
    data.qvel[ex.handles.object_dof[1]] = np.nan
    result = execute_grasp(model, data, GOOD, 0.05, executor=ex)
    assert outcome(result) == Outcome.SIM_ERROR
    assert "invalid" in result.sim_error and result.object_index == -1
    assert any("QVEL" in w for w in mujoco_warnings)  # MuJoCo noticed and reset the state


def test_options_refuse_a_lift_the_planner_cannot_run() -> None:
    for lift in (0.0, MAX_LIFT_M + 0.01):
        with pytest.raises(ConfigError, match="lift_m"):
            PlanningOptions(lift_m=lift)
    with pytest.raises(ConfigError, match="fallen_rise_m"):
        ExecutionOptions(fallen_rise_m=0.2)  # above the default lift
    ExecutionOptions(fallen_rise_m=0.2, planning=PlanningOptions(lift_m=0.25))


def test_the_highest_lift_is_reached_from_the_workspace_centre() -> None:
    """MAX_LIFT_M: a top-down grasp 3 cm above the table at the centre lifts that far at any
    yaw, and 5 cm higher is out of reach."""
    model, data = box_scene([CUBE])
    ex = GraspExecutor(model, options=ExecutionOptions(planning=PlanningOptions(lift_m=MAX_LIFT_M)))
    for yaw in np.radians([0.0, 45.0, 90.0, 135.0]):
        plan = ex.plan(data, top_down_grasp((0.0, 0.0, 0.03), yaw), 0.05).plan
        assert plan is not None, yaw
        top = ex.ik.forward(plan.lift[-1])
        assert top[2, 3] - ex.handles.table_top_z == pytest.approx(MAX_LIFT_M + 0.03, abs=2e-3)
        for up_m, reached in ((0.01, True), (0.05, False)):
            higher = top.copy()
            higher[2, 3] += up_m
            line = line_poses(top, higher, 0.01)[1:]
            results = ex.ik.solve_path(line, plan.lift[-1])
            assert (len(results) == len(line) and results[-1].converged) == reached, (yaw, up_m)


def test_heavy_slippery_box_slips() -> None:
    model, data = box_scene([BoxSpec(mass_kg=2.0)])
    ex = GraspExecutor(model)
    model.geom_friction[ex.handles.pad_geom, 0] = 0.2
    result = ex.execute(data, GOOD, width_m=0.05)
    assert outcome(result) == Outcome.SLIPPED
    assert result.closed_on_object and result.fell_out and not result.held_at_end
    assert result.object_index == 0 and result.rise_m < 0.05
    assert result.hold_ran_s < ex.options.hold_s


def test_remove_object_and_return_home() -> None:
    model, data = box_scene([BOX])
    ex = GraspExecutor(model)
    home_pinch = data.site_xpos[ex.handles.pinch_site].copy()
    assert outcome(ex.execute(data, GOOD, 0.05)) == Outcome.SUCCESS
    remove_object(model, data, ex.handles, 0)
    body = ex.handles.object_body[0]
    parked = data.xpos[body].copy()
    assert np.linalg.norm(parked[:2]) > 2.0
    assert is_parked(model, np.flatnonzero(model.geom_bodyid == body))
    assert return_home(ex, data)
    np.testing.assert_allclose(data.qpos[ex.handles.arm_qpos], ex.home_q, atol=1e-3)
    np.testing.assert_allclose(data.site_xpos[ex.handles.pinch_site], home_pinch, atol=2e-3)
    mujoco.mj_step(model, data, 250)
    np.testing.assert_allclose(data.xpos[body], parked, atol=1e-6)  # weightless, no drift
    # The scene is empty now: a grasp at the old spot closes on nothing.
    assert outcome(ex.execute(data, GOOD, 0.05)) == Outcome.EMPTY


@pytest.mark.parametrize("yaw", np.linspace(-np.pi, np.pi, 9))
def test_symmetric_twin_keeps_the_wrist_turn_small(scene, data, yaw) -> None:
    """A grasp and its twin rotated by pi about the approach are the same grasp: the plan
    takes the one needing less than a quarter turn of the wrist from home."""
    _, _, ex = scene
    plan = ex.plan(data, top_down_grasp((0.1, 0.1, 0.06), yaw), 0.05).plan
    assert plan is not None
    wrist_turn = abs(plan.approach[-1, 5] - ex.home_q[5])
    assert wrist_turn < np.pi / 2 + 0.35
    # The executed grasp has the same centre and approach, closing axis +-y.
    T = top_down_grasp((0.1, 0.1, 0.06), yaw)
    np.testing.assert_allclose(plan.T_world_grasp[:3, [0, 3]], T[:3, [0, 3]], atol=1e-12)
    assert abs(plan.T_world_grasp[:3, 1] @ T[:3, 1]) == pytest.approx(1.0)
