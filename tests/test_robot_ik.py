"""IK of the UR5e to pinch-site poses (hggd_sim.robot.ik)."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest

from hggd_sim.grasp.frames import top_down_grasp
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.robot.arm import RobotPlacement, pinch_site
from hggd_sim.robot.box_scene import box_scene
from hggd_sim.robot.ik import ArmIK, IKOptions
from hggd_sim.robot.planning import line_poses
from hggd_sim.transforms import rotation_angle

HOME = np.array(RobotPlacement().home_q)

# Private copy of the grasp -> pinch mapping (grasp x = pinch z, grasp y = pinch y,
# grasp z = -pinch x, same origin), so these tests do not depend on hggd_sim.grasp.frames.
_R_PINCH_GRASP = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def pinch_from_grasp(T_world_grasp: np.ndarray) -> np.ndarray:
    T = T_world_grasp.copy()
    T[:3, :3] = T_world_grasp[:3, :3] @ _R_PINCH_GRASP.T
    return T


@pytest.fixture(scope="module")
def scene() -> tuple[mujoco.MjModel, mujoco.MjData]:
    return box_scene()


@pytest.fixture(scope="module")
def ik(scene) -> ArmIK:
    return ArmIK(scene[0], HOME)


def scene_pinch_pose(model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """The pinch pose computed on the *scene* model, independently of the IK model."""
    data = mujoco.MjData(model)
    data.qpos[:6] = q
    mujoco.mj_kinematics(model, data)
    site = model.site(pinch_site(ROBOTIQ_2F85)).id
    T = np.eye(4)
    T[:3, :3] = data.site_xmat[site].reshape(3, 3)
    T[:3, 3] = data.site_xpos[site]
    return T


def test_ik_model_matches_scene_kinematics(scene, ik) -> None:
    model, _ = scene
    assert list(model.joint(j).qposadr[0] for j in range(6)) == list(range(6))
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = HOME + rng.uniform(-1.0, 1.0, 6)
        np.testing.assert_allclose(ik.forward(q), scene_pinch_pose(model, q), atol=1e-9)


def test_ik_table_is_the_scene_table(scene, ik) -> None:
    model, data = scene
    ik_data = mujoco.MjData(ik.model)
    mujoco.mj_kinematics(ik.model, ik_data)
    a, b = model.geom("table").id, ik.model.geom("table").id
    np.testing.assert_allclose(ik_data.geom_xpos[b], data.geom_xpos[a], atol=1e-12)
    np.testing.assert_allclose(ik_data.geom_xmat[b], data.geom_xmat[a], atol=1e-12)
    np.testing.assert_allclose(ik.model.geom_size[b], model.geom_size[a])


def test_reaches_a_grasp_pose_within_1mm_and_1deg(scene, ik) -> None:
    model, _ = scene
    target = pinch_from_grasp(top_down_grasp((0.05, -0.08, 0.06), yaw=0.7))
    result = ik.solve(target, HOME)
    assert result.converged
    reached = scene_pinch_pose(model, result.q)
    pos_err = np.linalg.norm(reached[:3, 3] - target[:3, 3])
    rot_err = rotation_angle(reached[:3, :3], target[:3, :3])
    assert pos_err < 1e-3 and rot_err < np.deg2rad(1.0)
    # The reported errors are the true ones, and the solve went past the acceptance bound.
    assert result.pos_err_m == pytest.approx(pos_err, abs=1e-9)
    assert result.rot_err_rad == pytest.approx(rot_err, abs=1e-9)
    assert pos_err < 1e-4 and 0 < result.iterations <= 20


def test_start_at_target_needs_no_iteration(ik) -> None:
    q = HOME + np.array([0.2, 0.3, -0.2, 0.1, 0.2, -0.3])
    result = ik.solve(ik.forward(q), q)
    assert result.converged and result.iterations == 0
    np.testing.assert_allclose(result.q, q)


def test_unreachable_pose_reports_failure_without_raising(ik) -> None:
    target = pinch_from_grasp(top_down_grasp((2.0, 0.0, 0.1)))
    result = ik.solve(target, HOME)
    assert not result.converged
    assert result.pos_err_m > 0.5
    assert result.iterations <= ik.options.max_iterations


def test_table_avoidance_blocks_a_pose_inside_the_table(scene, ik) -> None:
    """Without the limit IK happily puts the fingers into the table (planning's collision
    check catches that); with it, the same target does not converge."""
    target = pinch_from_grasp(top_down_grasp((0.1, 0.0, -0.03)))
    free = ik.solve(target, HOME)
    assert not ik.options.avoid_table and free.converged
    guarded = ArmIK(scene[0], HOME, IKOptions(avoid_table=True))
    blocked = guarded.solve(target, HOME)
    assert not blocked.converged and blocked.pos_err_m > 0.01
    m = guarded.model
    table = m.geom("table").id
    pads = [g for g in range(m.ngeom) if m.geom(g).name.endswith(("_pad1", "_pad2"))]
    assert len(pads) == 4

    def lowest_pad_distance(q: np.ndarray) -> float:
        guarded.configuration.update(q)
        fromto = np.zeros(6)
        data = guarded.configuration.data
        return min(mujoco.mj_geomDistance(m, data, g, table, 0.1, fromto) for g in pads)

    assert lowest_pad_distance(free.q) < -0.02
    assert lowest_pad_distance(blocked.q) > lowest_pad_distance(free.q) + 0.01


def test_solutions_respect_joint_limits(ik) -> None:
    lower, upper = ik.model.jnt_range[:, 0], ik.model.jnt_range[:, 1]
    for yaw in np.linspace(-np.pi, np.pi, 7):
        result = ik.solve(pinch_from_grasp(top_down_grasp((0.1, 0.1, 0.1), yaw)), HOME)
        assert result.converged
        assert np.all(result.q >= lower - 1e-9) and np.all(result.q <= upper + 1e-9)


def test_whole_workspace_reachable_top_down_from_home(ik) -> None:
    """Every point of the 30 cm workspace, 2-25 cm high, at 4 closing directions."""
    failures = []
    for x in np.linspace(-0.15, 0.15, 4):
        for y in np.linspace(-0.15, 0.15, 4):
            for z in (0.02, 0.25):
                for yaw in (0.0, np.pi / 4, np.pi / 2, -np.pi / 4):
                    target = pinch_from_grasp(top_down_grasp((x, y, z), yaw))
                    if not ik.solve(target, HOME).converged:
                        failures.append((x, y, z, yaw))
    assert failures == []


def test_tilted_approaches_reachable(ik) -> None:
    """Approaches tilted 45 degrees towards and sideways from the robot, 10 cm high."""
    for tilt_dir in ((1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (-1.0, 0.0)):
        x = np.array([0.7 * tilt_dir[0], 0.7 * tilt_dir[1], -0.7])
        x /= np.linalg.norm(x)
        y = np.cross(x, [0.0, 0.0, 1.0]) if abs(tilt_dir[0]) < 1 else np.array([0, 1.0, 0])
        y /= np.linalg.norm(y)
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
        T[:3, 3] = (0.05, 0.05, 0.1)
        assert ik.solve(pinch_from_grasp(T), HOME).converged, tilt_dir


def test_cartesian_path_stays_on_the_line(ik) -> None:
    start = pinch_from_grasp(top_down_grasp((0.1, -0.1, 0.16), 0.3))
    end = pinch_from_grasp(top_down_grasp((0.1, -0.1, 0.06), 0.3))
    poses = line_poses(start, end, 0.02)
    assert len(poses) == 6
    results = ik.solve_path(poses, ik.solve(start, HOME).q)
    assert len(results) == len(poses) and all(r.converged for r in results)
    # Joint-space interpolation between neighbouring waypoints deviates < 0.5 mm.
    qs = np.array([r.q for r in results])
    for a, b in zip(qs[:-1], qs[1:], strict=True):
        p = ik.forward(0.5 * (a + b))[:3, 3]
        off_line = np.linalg.norm(p[:2] - start[:2, 3])
        assert off_line < 5e-4


def test_solve_path_stops_at_the_first_failure(ik) -> None:
    poses = np.stack(
        [pinch_from_grasp(top_down_grasp(p)) for p in ((0.1, 0, 0.1), (3.0, 0, 0.1), (0, 0, 0.1))]
    )
    results = ik.solve_path(poses, HOME)
    assert len(results) == 2 and results[0].converged and not results[1].converged


def test_solve_time_about_a_millisecond(ik) -> None:
    rng = np.random.default_rng(1)
    targets = [
        pinch_from_grasp(top_down_grasp((*rng.uniform(-0.15, 0.15, 2), 0.08), rng.uniform(-1, 1)))
        for _ in range(30)
    ]
    times = []
    for T in targets:
        start = time.perf_counter()
        assert ik.solve(T, HOME).converged
        times.append(time.perf_counter() - start)
    # About 1 ms on a quiet core; loose bound for a shared machine.
    assert np.median(times) < 0.01


def test_private_grasp_mapping_matches_the_project_frames() -> None:
    from hggd_sim.grasp.frames import pinch_pose_from_grasp

    T = top_down_grasp((0.1, -0.05, 0.07), yaw=0.4)
    np.testing.assert_allclose(pinch_from_grasp(T), pinch_pose_from_grasp(T), atol=1e-12)
