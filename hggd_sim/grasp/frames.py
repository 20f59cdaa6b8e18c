"""The one fixed transform between the project's grasp frame and the 2F-85 ``pinch`` site.

Grasp frame (DESIGN.md, the same as GraspNet and HGGD):
    x: approach, into the object; y: closing, between the fingers; z = x cross y;
    origin: the grasp centre, midway between the finger pads.

Menagerie 2F-85 (``robotiq_2f85/2f85.xml``): the ``pinch`` site sits in the ``base`` body
on its +z with identity orientation, at the gripper model's
:attr:`~hggd_sim.grasp.gripper.GripperModel.pinch_in_base_m`. In that frame +z is the approach and the
fingers close along y (the right finger at +y, the left at -y). Hence

    grasp x = pinch z,   grasp y = pinch y,   grasp z = -pinch x,

and the grasp origin coincides with the pinch site. Every conversion between the two goes
through :data:`T_PINCH_GRASP`; nothing else in the project should hard-code the axes.
"""

from __future__ import annotations

import numpy as np

from hggd_sim.transforms import invert

#: (4, 4) maps grasp-frame points to ``pinch``-site-frame points (columns: grasp axes in pinch).
T_PINCH_GRASP = np.array(
    [
        [0.0, 0.0, -1.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
#: (4, 4) the inverse of :data:`T_PINCH_GRASP`.
T_GRASP_PINCH = invert(T_PINCH_GRASP)

#: (4, 4) rotation by pi about grasp x: the gripper's symmetry.
T_FLIP = np.diag([1.0, -1.0, -1.0, 1.0])


def pinch_pose_from_grasp(T_world_grasp: np.ndarray) -> np.ndarray:
    """Pose of the 2F-85 ``pinch`` site that realises a grasp.

    Args:
        T_world_grasp: (4, 4) or (N, 4, 4) grasp frames in the world.

    Returns:
        T_world_pinch with the same shape.
    """
    return np.asarray(T_world_grasp, dtype=np.float64) @ T_GRASP_PINCH


def grasp_pose_from_pinch(T_world_pinch: np.ndarray) -> np.ndarray:
    """Grasp frame of a 2F-85 whose ``pinch`` site is at ``T_world_pinch`` ((4, 4) or (N, 4, 4))."""
    return np.asarray(T_world_pinch, dtype=np.float64) @ T_PINCH_GRASP


def flip_symmetric(T_world_grasp: np.ndarray) -> np.ndarray:
    """The symmetric twin of a grasp: rotated by pi about its own x (approach) axis.

    The centre and approach are unchanged; closing (y) and height (z) axes are negated.

    Args:
        T_world_grasp: (4, 4) or (N, 4, 4).
    """
    return np.asarray(T_world_grasp, dtype=np.float64) @ T_FLIP


def top_down_grasp(position: np.ndarray | tuple[float, float, float], yaw: float = 0.0) -> np.ndarray:
    """T_world_grasp (4, 4) approaching straight down (-z), closing along (cos yaw, sin yaw, 0)."""
    x = np.array([0.0, 0.0, -1.0])
    y = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
    T[:3, 3] = position
    return T
