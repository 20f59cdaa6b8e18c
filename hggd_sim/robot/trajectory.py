"""Smooth joint trajectories through waypoints, and their setpoints for position servos.

A trajectory is a joint path ``q(s)`` through K waypoints, s in [0, 1], timed by the
minimum-jerk (quintic) scaling ``s(t) = 10 u^3 - 15 u^4 + 6 u^5`` with ``u = t / T``: it
starts and ends at rest with zero acceleration. Between waypoints the path is a
shape-preserving cubic (PCHIP) in s, where s is proportional to the cumulative joint
distance, so closely spaced IK waypoints of a straight Cartesian line stay on the line and
the path never overshoots a waypoint.

Streaming to the UR5e servos: Menagerie's UR5e actuators are position servos with
damping, ``tau = kp (ctrl - q) - kv qdot``. Following a moving reference with plain
``ctrl = q_ref`` lags by ``(kv / kp) qdot`` (0.2 s times the joint speed, up to 0.1 rad).
:func:`servo_setpoints` adds that velocity feed-forward, ``ctrl = q_ref + (kv / kp) qdot_ref``,
so that ``tau = kp (q_ref - q) + kv (qdot_ref - qdot)``: a PD tracker with no lag.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.interpolate import PchipInterpolator

#: Peak of ds/du of the minimum-jerk scaling (at u = 1/2).
MIN_JERK_PEAK_RATE = 1.875


def min_jerk(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk scaling ``s(u)``, ``ds/du`` and ``d2s/du2`` for u in [0, 1] (clipped)."""
    u = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    s = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    ds = 30.0 * u**2 * (1.0 - u) ** 2
    dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return s, ds, dds


@dataclass(frozen=True)
class JointTrajectory:
    """A timed joint path from rest to rest.

    Attributes:
        q_knots: (K, n) joint waypoints in radians, K >= 2.
        s_knots: (K,) strictly increasing path parameter of each waypoint, 0 to 1.
        duration_s: time from the first to the last waypoint.
    """

    q_knots: np.ndarray
    s_knots: np.ndarray
    duration_s: float

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions, velocities and accelerations, each (T, n), at times ``t`` (T,)."""
        t = np.asarray(t, dtype=np.float64)
        if len(self.s_knots) < 2 or self.duration_s <= 0.0:
            q = np.broadcast_to(self.q_knots[-1], (len(t), self.q_knots.shape[1])).copy()
            return q, np.zeros_like(q), np.zeros_like(q)
        T = self.duration_s
        s, ds_du, dds_du = min_jerk(t / T)
        path = PchipInterpolator(self.s_knots, self.q_knots, axis=0)
        dq_ds = path.derivative()(s)
        qdot = dq_ds * (ds_du / T)[:, None]
        qddot = path.derivative(2)(s) * (ds_du / T)[:, None] ** 2 + dq_ds * (dds_du / T**2)[:, None]
        return path(s), qdot, qddot

    @property
    def end(self) -> np.ndarray:
        """(n,) the final joint positions."""
        return self.q_knots[-1].copy()


def plan_trajectory(
    q_waypoints: np.ndarray, max_joint_speed: float | np.ndarray, min_duration_s: float = 0.0
) -> JointTrajectory:
    """Time a path through ``q_waypoints`` (K, n) so no joint exceeds ``max_joint_speed``.

    Args:
        q_waypoints: (K, n) radians; repeated consecutive waypoints are dropped.
        max_joint_speed: rad/s, a scalar or (n,) per joint.
        min_duration_s: lower bound on the duration, e.g. from a Cartesian speed limit.

    Returns:
        The trajectory; a single distinct waypoint gives a zero-length one (holds still).
    """
    q = np.atleast_2d(np.asarray(q_waypoints, dtype=np.float64))
    steps = np.abs(np.diff(q, axis=0)).max(axis=1) if len(q) > 1 else np.zeros(0)
    keep = np.concatenate([[True], steps > 1e-9])
    q, steps = q[keep], steps[steps > 1e-9]
    if len(q) < 2:
        return JointTrajectory(q, np.zeros(1), 0.0)
    s = np.concatenate([[0.0], np.cumsum(steps)])
    s /= s[-1]
    # Peak joint speed = max |dq/ds| * max ds/dt; sample dq/ds densely (PCHIP may exceed
    # the secant slopes slightly at interior knots).
    grid = np.linspace(0.0, 1.0, 16 * len(q) + 1)
    slope = np.abs(PchipInterpolator(s, q, axis=0).derivative()(grid)).max(axis=0)
    speed = np.broadcast_to(np.asarray(max_joint_speed, dtype=np.float64), slope.shape)
    duration = max(min_duration_s, float(MIN_JERK_PEAK_RATE * np.max(slope / speed)))
    return JointTrajectory(q, s, duration)


def servo_lead_s(model: mujoco.MjModel, actuator_ids: np.ndarray) -> np.ndarray:
    """(n,) ``kv / kp`` of position servos (gain ``kp``, bias ``-kp q - kv qdot``)."""
    kp = model.actuator_gainprm[actuator_ids, 0]
    kv = -model.actuator_biasprm[actuator_ids, 2]
    return kv / kp


def servo_setpoints(
    trajectory: JointTrajectory,
    timestep_s: float,
    lead_s: np.ndarray,
    inertia_over_kp: np.ndarray | None = None,
) -> np.ndarray:
    """(N, n) actuator commands, one per physics step, ``N = ceil(duration / timestep)``.

    ``ctrl = q + lead_s * qdot + inertia_over_kp @ qddot``: the velocity feed-forward
    cancels the servo damping, the optional acceleration feed-forward (``M / kp``, (n, n),
    rows divided by each servo's kp) supplies the torque the acceleration needs, which would
    otherwise come from a tracking error. Row k is applied before step k and holds over it,
    so it targets the state at the end of the step, ``t = (k + 1) * timestep``; the last
    row is the final waypoint at rest.
    """
    n_steps = max(1, int(np.ceil(trajectory.duration_s / timestep_s - 1e-9)))
    t = np.minimum(np.arange(1, n_steps + 1) * timestep_s, trajectory.duration_s)
    q, qdot, qddot = trajectory.sample(t)
    ctrl = q + qdot * lead_s
    if inertia_over_kp is not None:
        ctrl += qddot @ np.asarray(inertia_over_kp).T
    return ctrl


def arm_inertia_over_kp(
    model: mujoco.MjModel,
    scratch: mujoco.MjData,
    qpos_adr: np.ndarray,
    dof_adr: np.ndarray,
    actuator_ids: np.ndarray,
    q: np.ndarray,
) -> np.ndarray:
    """(n, n) the arm block of the joint-space inertia at ``q``, rows divided by servo kp.

    ``scratch`` is a spare ``MjData`` of ``model``; its other joints keep their values.
    """
    scratch.qpos[qpos_adr] = q
    mujoco.mj_kinematics(model, scratch)
    mujoco.mj_comPos(model, scratch)
    mujoco.mj_makeM(model, scratch)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, scratch, M)
    return M[np.ix_(dof_adr, dof_adr)] / model.actuator_gainprm[actuator_ids, 0][:, None]
