"""What the UR5e + 2F-85 can execute: approach cone, table clearance, workspace bounds.

Shared by the geometric detectors, so the oracle and the antipodal baseline reject the same
grasps for the same reasons:

* approach within ``max_approach_deg`` of straight down (the arm reaches downward grasps
  best; side grasps low on a pile sweep the neighbours);
* the fingertips stay ``table_clearance_m`` above the table while closing: the 2F-85's
  fingertips advance up to 13 mm along the approach as the jaws close, so the tip depth
  is taken at the width where the pads meet the object (the contact width);
* the grasp centre inside the workspace polygon on the table (a real robot knows its
  workspace): by default the convex octagon :data:`DEFAULT_WORKSPACE_XY_M`, where the UR5e
  (base at x = -0.62 m) reaches a straight-down grasp 2-3 cm above the table at every yaw of
  the closing axis and the camera sees the table top. ``experiments/reach_map.py`` maps both:
  straight down, the arm reaches -0.50 <= x <= 0.10 m at |y| <= 0.45 m, x = 0.20 m at
  |y| <= 0.30 m and x = 0.25 m at |y| <= 0.15 m, nothing past x = 0.25 m; the camera sees the
  table from x = -0.45 m to x = 0.25 m (on the +x edges a grasp 8 cm above the table is
  out of reach, as it was at the earlier rectangle's +x corners);
* no 2F-85 box below the table top, at the grasp width nor fully open
  (:func:`table_free`; a cropped cloud holds no table points to collide with).

:func:`lift_to_clear_table` moves a grasp that is too deep back along its approach, as far
as the contacts stay on the pads, instead of dropping it: low objects need it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hggd_sim.errors import ConfigError
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.scene.names import TABLE_TOP_Z

#: Vertices (x, y) of the default workspace polygon, metres, counter-clockwise.
DEFAULT_WORKSPACE_XY_M: tuple[tuple[float, float], ...] = (
    (-0.40, -0.40),
    (0.10, -0.40),
    (0.20, -0.30),
    (0.25, -0.15),
    (0.25, 0.15),
    (0.20, 0.30),
    (0.10, 0.40),
    (-0.40, 0.40),
)


@dataclass(frozen=True)
class ExecutionLimits:
    """Which grasps the robot can execute.

    Attributes:
        max_approach_deg: largest angle between the approach and straight down, degrees.
        table_top_z: height of the table top in the world, metres.
        table_clearance_m: the fingertips stay this far above the table top.
        workspace_xy_m: vertices (x, y) of the convex polygon on the table that grasp centres
            must lie in, counter-clockwise, metres.
        pad_contact_margin_m: a lifted grasp keeps its contacts this far behind the fingertips.
    """

    max_approach_deg: float = 60.0
    table_top_z: float = TABLE_TOP_Z
    table_clearance_m: float = 0.003
    workspace_xy_m: tuple[tuple[float, float], ...] = DEFAULT_WORKSPACE_XY_M
    pad_contact_margin_m: float = 0.005

    def validate(self) -> None:
        if not 0.0 < self.max_approach_deg <= 180.0:
            raise ConfigError("", "max_approach_deg", f"must be in (0, 180], got {self.max_approach_deg}")
        if self.table_clearance_m < 0.0:
            raise ConfigError("", "table_clearance_m", "must be >= 0")
        _check_convex_polygon(self.workspace_xy_m, "workspace_xy_m")
        if self.pad_contact_margin_m < 0.0:
            raise ConfigError("", "pad_contact_margin_m", "must be >= 0")


def _check_convex_polygon(vertices: tuple[tuple[float, float], ...], field: str) -> None:
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3 or not np.isfinite(v).all():
        raise ConfigError("", field, f"must be at least 3 finite (x, y) vertices, got {vertices}")
    edge = np.roll(v, -1, axis=0) - v
    after = np.roll(edge, -1, axis=0)
    turn = edge[:, 0] * after[:, 1] - edge[:, 1] * after[:, 0]
    # Convex and counter-clockwise: every turn is to the left, and they add up to one full
    # turn (a star drawn with left turns only goes round twice).
    total = np.arctan2(turn, np.einsum("ek,ek->e", edge, after)).sum()
    if np.any(np.linalg.norm(edge, axis=1) < 1e-6) or np.any(turn <= 0.0) or abs(total - 2 * np.pi) > 1e-6:
        raise ConfigError(
            "", field, f"must be a convex polygon with its vertices counter-clockwise, got {vertices}"
        )


def workspace_depth_m(xy: np.ndarray, limits: ExecutionLimits) -> np.ndarray:
    """(N,) signed distance of each point (N, 2) inside the workspace polygon from its nearest
    edge line, metres: positive inside, negative outside (for a convex polygon, >= -d means
    inside the polygon grown by d with mitred corners)."""
    xy = np.asarray(xy).reshape(-1, 2)
    dtype = xy.dtype if xy.dtype in (np.float32, np.float64) else np.float64
    v = np.asarray(limits.workspace_xy_m, dtype=np.float64)
    edge = np.roll(v, -1, axis=0) - v
    inward = np.stack([-edge[:, 1], edge[:, 0]], axis=1) / np.linalg.norm(edge, axis=1, keepdims=True)
    offset = np.einsum("ek,ek->e", v, inward)  # inward . p - offset is the distance to edge e
    x, y = xy[:, 0].astype(dtype, copy=False), xy[:, 1].astype(dtype, copy=False)
    depth = np.full(len(xy), np.inf, dtype=dtype)
    for (nx, ny), c in zip(inward.astype(dtype), offset.astype(dtype)):
        np.minimum(depth, x * nx + y * ny - c, out=depth)
    return depth


def angle_from_vertical(T_world_grasp: np.ndarray) -> np.ndarray:
    """(N,) angle between each approach (grasp x) and straight down (-z), radians."""
    return np.arccos(np.clip(-np.asarray(T_world_grasp)[:, 2, 0], -1.0, 1.0))


def lowest_fingertip_z(
    T_world_grasp: np.ndarray, contact_width_m: np.ndarray | float, gripper: GripperModel
) -> np.ndarray:
    """(N,) world z of ``gripper``'s lowest pad-tip corner when the pads reach the contact width.

    The pad tips sit at grasp x = ``fingertip_x_m(contact_width)``, span |y| from w/2 to
    w/2 + pad thickness and |z| up to half the pad height.
    """
    T = np.asarray(T_world_grasp, dtype=np.float64)
    w = np.broadcast_to(np.asarray(contact_width_m, dtype=np.float64), (len(T),))
    tip = gripper.fingertip_x_m(w)
    return (
        T[:, 2, 3]
        + T[:, 2, 0] * tip
        - np.abs(T[:, 2, 1]) * (0.5 * w + gripper.pad_size_m[1])
        - np.abs(T[:, 2, 2]) * 0.5 * gripper.pad_size_m[2]
    )


def max_back_m(
    contact_width_m: np.ndarray | float, limits: ExecutionLimits, gripper: GripperModel
) -> np.ndarray:
    """How far a grasp may move back along its approach with its contacts (at grasp x = 0
    before the move, ``contact_width_m`` apart) still ``pad_contact_margin_m`` behind the
    fingertips of ``gripper``: ``fingertip_x(contact) - pad_contact_margin_m``, metres."""
    return gripper.fingertip_x_m(contact_width_m) - limits.pad_contact_margin_m


def lift_to_clear_table(
    T_world_grasp: np.ndarray,
    contact_width_m: np.ndarray | float,
    limits: ExecutionLimits,
    gripper: GripperModel,
) -> tuple[np.ndarray, np.ndarray]:
    """Move grasps back along their approach until ``gripper``'s fingertips clear the table.

    A grasp may move back by at most ``fingertip_x(contact) - pad_contact_margin_m`` (its
    contacts, at grasp x = 0 before the move, must stay on the pads); it needs a downward
    approach to rise at all.

    Returns:
        T: (N, 4, 4) the grasps, moved where needed (a copy).
        ok: (N,) bool, the fingertips clear the table (after the move).
    """
    T = np.array(T_world_grasp, dtype=np.float64, copy=True)
    w = np.broadcast_to(np.asarray(contact_width_m, dtype=np.float64), (len(T),))
    deficit = limits.table_top_z + limits.table_clearance_m - lowest_fingertip_z(T, w, gripper)
    rise_per_m = -T[:, 2, 0]  # height gained per metre moved back along -x
    with np.errstate(divide="ignore", invalid="ignore"):
        back = np.where(deficit > 0.0, deficit / rise_per_m, 0.0)
    max_back = max_back_m(w, limits, gripper)
    ok = (deficit <= 0.0) | ((rise_per_m > 1e-6) & (back <= max_back))
    move = ok & (deficit > 0.0)
    T[move, :3, 3] -= back[move, None] * T[move, :3, 0]
    return T, ok


def execution_mask(T_world_grasp: np.ndarray, limits: ExecutionLimits) -> np.ndarray:
    """(N,) bool, approach within the cone and centre within the workspace polygon."""
    T = np.asarray(T_world_grasp, dtype=np.float64)
    cone = angle_from_vertical(T) <= np.radians(limits.max_approach_deg) + 1e-9
    return cone & (workspace_depth_m(T[:, :2, 3], limits) >= -1e-9)


def table_height_m(
    T_world_grasp: np.ndarray, width_m: np.ndarray | float, limits: ExecutionLimits, gripper: GripperModel
) -> np.ndarray:
    """(N,) height of the lowest point of any of ``gripper``'s boxes above the table top, at the grasp
    width and fully open, metres (negative: below it). Moving a grasp by d (world) adds d_z."""
    T = np.asarray(T_world_grasp, dtype=np.float64).reshape(-1, 4, 4)
    lowest = np.full(len(T), np.inf)
    for opening in (width_m, gripper.max_width_m):
        boxes = gripper.boxes(np.broadcast_to(np.asarray(opening, dtype=np.float64), (len(T),)))
        centre_z = T[:, 2, 3, None] + np.einsum("nj,nbj->nb", T[:, 2, :3], boxes.center)
        reach_z = np.einsum("nbj,nj->nb", boxes.half_extent, np.abs(T[:, 2, :3]))
        lowest = np.minimum(lowest, (centre_z - reach_z).min(axis=1, initial=np.inf))
    return lowest - limits.table_top_z


def table_free(
    T_world_grasp: np.ndarray, width_m: np.ndarray | float, limits: ExecutionLimits, gripper: GripperModel
) -> np.ndarray:
    """(N,) bool, no box of ``gripper`` reaches below the table top at the grasp width nor fully open
    (a box touching the table top counts as reaching it, as in
    :func:`hggd_sim.grasp.gripper_collision.gripper_hull_collisions`)."""
    return table_height_m(T_world_grasp, width_m, limits, gripper) > 0.0
