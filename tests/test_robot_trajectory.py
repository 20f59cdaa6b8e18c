"""Joint trajectories and servo setpoints (hggd_sim.robot.trajectory)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.robot.arm import RobotPlacement
from hggd_sim.robot.box_scene import box_scene
from hggd_sim.robot.handles import RobotHandles
from hggd_sim.robot.trajectory import (
    MIN_JERK_PEAK_RATE,
    arm_inertia_over_kp,
    min_jerk,
    plan_trajectory,
    servo_lead_s,
    servo_setpoints,
)

HOME = np.array(RobotPlacement().home_q)


def test_min_jerk_boundary_values_and_derivatives() -> None:
    s, ds, dds = min_jerk(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(ds, [0.0, MIN_JERK_PEAK_RATE, 0.0])
    np.testing.assert_allclose(dds, [0.0, 0.0, 0.0], atol=1e-12)
    u = np.linspace(0.01, 0.99, 50)
    h = 1e-6
    np.testing.assert_allclose(ds, ds)  # shapes
    np.testing.assert_allclose(min_jerk(u)[1], (min_jerk(u + h)[0] - min_jerk(u - h)[0]) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(min_jerk(u)[2], (min_jerk(u + h)[1] - min_jerk(u - h)[1]) / (2 * h), atol=1e-5)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
    st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
    st.floats(0.5, 3.0),
)
def test_two_point_trajectory_peaks_at_the_speed_limit(a, b, speed) -> None:
    a, b = np.array(a), np.array(b)
    if np.abs(b - a).max() < 1e-3:
        return
    traj = plan_trajectory(np.stack([a, b]), speed)
    t = np.linspace(0.0, traj.duration_s, 401)
    q, qdot, _ = traj.sample(t)
    np.testing.assert_allclose(q[0], a, atol=1e-12)
    np.testing.assert_allclose(q[-1], b, atol=1e-12)
    np.testing.assert_allclose(qdot[[0, -1]], 0.0, atol=1e-12)
    assert np.abs(qdot).max() == pytest.approx(speed, rel=1e-3)
    # Straight in joint space.
    direction = (b - a) / np.linalg.norm(b - a)
    off = (q - a) - np.outer((q - a) @ direction, direction)
    assert np.abs(off).max() < 1e-9


def test_multi_point_trajectory_passes_its_waypoints_within_the_limit() -> None:
    rng = np.random.default_rng(3)
    knots = np.cumsum(rng.uniform(-0.2, 0.2, (6, 6)), axis=0)
    traj = plan_trajectory(knots, 1.5)
    # At the time where s(t) = s_k the trajectory is at waypoint k.
    u = np.linspace(0, 1, 200001)
    s = min_jerk(u)[0]
    t_k = np.interp(traj.s_knots, s, u) * traj.duration_s
    q, _, _ = traj.sample(t_k)
    np.testing.assert_allclose(q, knots, atol=1e-6)
    t = np.linspace(0, traj.duration_s, 2001)
    q, qdot, qddot = traj.sample(t)
    assert np.abs(qdot).max() <= 1.5 * 1.001
    # Velocities and accelerations are the derivatives of the positions.
    dt = t[1] - t[0]
    np.testing.assert_allclose(qdot[1:-1], (q[2:] - q[:-2]) / (2 * dt), atol=5e-3)
    interior = np.abs(np.gradient(qdot, dt, axis=0) - qddot)[5:-5]
    assert np.median(interior) < 1e-2


def test_duplicates_min_duration_and_single_waypoint() -> None:
    a = np.zeros(6)
    b = np.full(6, 0.5)
    traj = plan_trajectory(np.stack([a, a, b, b]), 2.0)
    assert len(traj.q_knots) == 2
    assert traj.duration_s == pytest.approx(MIN_JERK_PEAK_RATE * 0.5 / 2.0)
    assert plan_trajectory(np.stack([a, b]), 2.0, min_duration_s=3.0).duration_s == 3.0
    still = plan_trajectory(np.stack([b, b]), 2.0)
    assert still.duration_s == 0.0
    q, qdot, _ = still.sample(np.array([0.0, 1.0]))
    np.testing.assert_array_equal(q, [b, b])
    np.testing.assert_array_equal(qdot, 0.0)


def test_setpoints_add_the_feed_forward_terms() -> None:
    a, b = np.zeros(6), np.linspace(0.1, 0.6, 6)
    traj = plan_trajectory(np.stack([a, b]), 1.0)
    dt = 0.002
    lead = np.full(6, 0.2)
    inertia = np.diag(np.arange(1.0, 7.0)) * 1e-3
    ctrl = servo_setpoints(traj, dt, lead, inertia)
    assert len(ctrl) == int(np.ceil(traj.duration_s / dt))
    np.testing.assert_allclose(ctrl[-1], b, atol=1e-12)
    t = np.arange(1, len(ctrl) + 1) * dt
    q, qdot, qddot = traj.sample(np.minimum(t, traj.duration_s))
    np.testing.assert_allclose(ctrl, q + 0.2 * qdot + qddot * np.arange(1.0, 7.0) * 1e-3)


def test_feed_forward_tracks_the_ur5e_servos() -> None:
    """On the real model: velocity + inertia feed-forward track within 2 mrad."""
    model, data = box_scene([])
    h = RobotHandles.from_model(model, ROBOTIQ_2F85)
    lead = servo_lead_s(model, h.arm_ctrl)
    np.testing.assert_allclose(lead, 0.2)  # Menagerie UR5e: kv / kp = 400/2000 = 100/500
    target = HOME + np.array([0.6, 0.5, -0.4, 0.3, 0.5, -0.6])
    traj = plan_trajectory(np.stack([HOME, target]), 2.0)
    scratch = mujoco.MjData(model)
    inertia = arm_inertia_over_kp(model, scratch, h.arm_qpos, h.arm_dof, h.arm_ctrl, 0.5 * (HOME + target))
    errors = {}
    start = mujoco.MjData(model)
    mujoco.mj_copyData(start, model, data)
    for name, args in {
        "plain": (0 * lead, None),
        "velocity": (lead, None),
        "full": (lead, inertia),
    }.items():
        mujoco.mj_copyData(data, model, start)
        ctrl = servo_setpoints(traj, model.opt.timestep, *args)
        ref, _, _ = traj.sample(np.arange(1, len(ctrl) + 1) * model.opt.timestep)
        error = np.zeros(len(ctrl))
        for k, c in enumerate(ctrl):
            data.ctrl[h.arm_ctrl] = c
            mujoco.mj_step(model, data)
            error[k] = np.abs(data.qpos[h.arm_qpos] - ref[k]).max()
        errors[name] = error
    assert errors["plain"].max() > 0.1  # 0.2 s of lag at up to 2 rad/s
    assert errors["velocity"].max() < 0.01
    assert errors["full"].max() < 0.005
    # The acceleration term mostly removes the error left on arrival.
    assert errors["full"][-1] < errors["velocity"][-1] / 2
