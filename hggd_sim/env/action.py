"""The environments' action: one grasp as a flat vector, and its conversion to :class:`Grasps`.

Layout, (8,) float64, world frame, metres::

    [x, y, z, qw, qx, qy, qz, width_m]

``x, y, z`` is the grasp centre and ``(qw, qx, qy, qz)`` the rotation of the grasp frame
(x approach, y closing, z = x cross y; :mod:`hggd_sim.grasp.grasps`), normalised before use;
``width_m`` is the jaw opening, in [0, the gripper's stroke] (:func:`action_bounds`). An
action whose quaternion is zero (norm below :data:`NO_GRASP_NORM`), such as :data:`NO_GRASP`,
declares that the agent proposes no grasp: the attempt is ``no_grasp`` and, as in
``hggd-sim run``, it ends the episode.
"""

from __future__ import annotations

import numpy as np

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.scene.names import TABLE_TOP_Z
from hggd_sim.transforms import make_T, matrix_to_quat_wxyz, quat_wxyz_to_matrix

#: The names of the action's entries, in order.
ACTION_FIELDS = ("x", "y", "z", "qw", "qx", "qy", "qz", "width_m")
#: A quaternion shorter than this means "no grasp".
NO_GRASP_NORM = 1e-6
#: The action that proposes no grasp.
NO_GRASP = np.array([0.0, 0.0, TABLE_TOP_Z, 0.0, 0.0, 0.0, 0.0, 0.0])


class ActionError(ValueError):
    """An action that is not a grasp in the documented layout; the message names the field."""


def action_bounds(gripper: GripperModel) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), each (8,): the grasp centre within a box around the table (metres), the
    quaternion entries in [-1, 1], the width in [0, ``gripper``'s stroke]."""
    low = np.array([-0.5, -0.5, TABLE_TOP_Z - 0.05, -1.0, -1.0, -1.0, -1.0, 0.0])
    high = np.array([0.5, 0.5, TABLE_TOP_Z + 0.5, 1.0, 1.0, 1.0, 1.0, gripper.max_width_m])
    return low, high


def grasp_action(T_world_grasp: np.ndarray, width_m: float) -> np.ndarray:
    """The (8,) action of one grasp: ``T_world_grasp`` (4, 4), ``width_m`` in metres."""
    T = np.asarray(T_world_grasp, dtype=np.float64)
    if T.shape != (4, 4):
        raise ActionError(f"T_world_grasp must be (4, 4), got {T.shape}")
    q = matrix_to_quat_wxyz(T[:3, :3])
    return np.concatenate([T[:3, 3], q, [float(width_m)]])


def action_to_grasps(action: np.ndarray | Grasps, gripper: GripperModel) -> Grasps:
    """The ranked batch an action stands for: a :class:`Grasps` as it is, an (8,) vector as
    one grasp of score 1 (within :func:`action_bounds` of ``gripper``), or no grasp (N = 0)
    for a zero quaternion."""
    if isinstance(action, Grasps):
        return action
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (len(ACTION_FIELDS),):
        raise ActionError(f"action must be {len(ACTION_FIELDS)} values {ACTION_FIELDS}, got shape {a.shape}")
    for name, value, lo, hi in zip(ACTION_FIELDS, a, *action_bounds(gripper)):
        if not np.isfinite(value):
            raise ActionError(f"action field '{name}' is {value}, must be finite")
        if not lo <= value <= hi:
            raise ActionError(f"action field '{name}' is {value}, must be in [{lo}, {hi}]")
    q = a[3:7]
    norm = float(np.linalg.norm(q))
    if norm < NO_GRASP_NORM:
        return Grasps.empty()
    T = make_T(quat_wxyz_to_matrix(q / norm), a[:3])
    return Grasps(T[None], a[7:8].copy(), np.ones(1))
