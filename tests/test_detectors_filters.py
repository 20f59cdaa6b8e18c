"""Execution filters: approach cone, fingertips above the table, workspace, table boxes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hggd_sim.detectors.filters import (
    ExecutionLimits,
    angle_from_vertical,
    execution_mask,
    lift_to_clear_table,
    lowest_fingertip_z,
    table_free,
    table_height_m,
    workspace_depth_m,
)
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.transforms import make_T

TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # x down, y along y
HORIZONTAL = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # x along world x


def _grasp(R, center) -> np.ndarray:
    return make_T(np.asarray(R, float), np.asarray(center, float))[None]


def test_workspace_depth_is_the_signed_distance_to_the_nearest_edge():
    square = ExecutionLimits(workspace_xy_m=((0.0, 0.0), (0.2, 0.0), (0.2, 0.2), (0.0, 0.2)))
    xy = np.array([[0.1, 0.1], [0.05, 0.1], [0.2, 0.1], [0.25, 0.1], [0.1, -0.03]])
    np.testing.assert_allclose(workspace_depth_m(xy, square), [0.1, 0.05, 0.0, -0.05, -0.03], atol=1e-12)
    # The default octagon: its slanted +x edges cut the corners a rectangle would keep.
    limits = ExecutionLimits()
    limits.validate()
    inside = workspace_depth_m(np.array([[-0.39, 0.39], [0.24, 0.0], [0.15, 0.34], [0.0, 0.0]]), limits)
    outside = workspace_depth_m(np.array([[0.25, 0.3], [0.2, 0.35], [0.3, 0.0], [-0.45, 0.0]]), limits)
    assert np.all(inside > 0.0) and np.all(outside < 0.0)


def test_angle_from_vertical():
    tilt = Rotation.from_euler("y", 40, degrees=True).as_matrix() @ TOP_DOWN
    T = np.concatenate([_grasp(TOP_DOWN, [0, 0, 0]), _grasp(HORIZONTAL, [0, 0, 0]), _grasp(tilt, [0, 0, 0])])
    np.testing.assert_allclose(np.degrees(angle_from_vertical(T)), [0.0, 90.0, 40.0], atol=1e-9)


def test_execution_mask_cone_and_workspace():
    # A rectangle 0.1 m deep (x) and 0.2 m wide (y), centred at x = 0.1 m.
    limits = ExecutionLimits(
        max_approach_deg=60.0, workspace_xy_m=((0.05, -0.10), (0.15, -0.10), (0.15, 0.10), (0.05, 0.10))
    )
    tilt70 = Rotation.from_euler("y", 70, degrees=True).as_matrix() @ TOP_DOWN
    T = np.concatenate(
        [
            _grasp(TOP_DOWN, [0.12, 0.04, 0.05]),
            _grasp(TOP_DOWN, [0.0, 0.0, 0.05]),
            _grasp(tilt70, [0.1, 0, 0.05]),
            _grasp(TOP_DOWN, [0.1, -0.09, 0.05]),  # 9 cm out in y: inside
            _grasp(TOP_DOWN, [0.19, 0.0, 0.05]),  # 9 cm out in x: outside
        ]
    )
    np.testing.assert_array_equal(execution_mask(T, limits), [True, False, False, True, False])


def test_lowest_fingertip_of_a_top_down_grasp():
    T = _grasp(TOP_DOWN, [0.0, 0.0, 0.05])
    z = lowest_fingertip_z(T, 0.03, ROBOTIQ_2F85)
    np.testing.assert_allclose(z, 0.05 - ROBOTIQ_2F85.fingertip_x_m(0.03), atol=1e-12)
    # Tilted about the closing axis, the pad's height (grasp z) dips too.
    tilted = Rotation.from_euler("y", 30, degrees=True).as_matrix() @ TOP_DOWN
    z30 = lowest_fingertip_z(_grasp(tilted, [0.0, 0.0, 0.05]), 0.03, ROBOTIQ_2F85)
    expected = (
        0.05
        - np.cos(np.radians(30)) * ROBOTIQ_2F85.fingertip_x_m(0.03)
        - np.sin(np.radians(30)) * ROBOTIQ_2F85.pad_size_m[2] / 2
    )
    np.testing.assert_allclose(z30, expected, atol=1e-12)


def test_lift_moves_a_low_grasp_just_clear():
    limits = ExecutionLimits(table_clearance_m=0.003)
    T = _grasp(TOP_DOWN, [0.0, 0.0, 0.012])  # a 24 mm tall object grasped at mid-height
    moved, ok = lift_to_clear_table(T, 0.03, limits, ROBOTIQ_2F85)
    assert ok[0]
    np.testing.assert_allclose(lowest_fingertip_z(moved, 0.03, ROBOTIQ_2F85), 0.003, atol=1e-12)
    np.testing.assert_allclose(moved[0, :2, 3], [0.0, 0.0])  # straight back along the approach
    assert moved[0, 2, 3] > 0.012
    np.testing.assert_array_equal(T[0, 2, 3], 0.012)  # the input is left alone


def test_lift_refuses_what_would_slip_off_the_pads_or_cannot_rise():
    limits = ExecutionLimits()
    deep = _grasp(TOP_DOWN, [0.0, 0.0, -0.01])  # would need more than the tip reach
    side = _grasp(HORIZONTAL, [0.0, 0.0, 0.005])  # horizontal: moving back does not rise
    high = _grasp(TOP_DOWN, [0.0, 0.0, 0.08])
    T, ok = lift_to_clear_table(np.concatenate([deep, side, high]), 0.03, limits, ROBOTIQ_2F85)
    np.testing.assert_array_equal(ok, [False, False, True])
    np.testing.assert_array_equal(T[2], high[0])


@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 60.0), st.floats(0.0, 360.0), st.floats(-0.01, 0.05), st.floats(0.005, 0.08))
def test_lifted_grasps_always_clear_the_table(tilt_deg, yaw_deg, z, contact):
    limits = ExecutionLimits()
    R = Rotation.from_euler("zy", [yaw_deg, tilt_deg], degrees=True).as_matrix() @ TOP_DOWN
    T, ok = lift_to_clear_table(_grasp(R, [0.0, 0.0, z]), contact, limits, ROBOTIQ_2F85)
    if ok[0]:
        assert (
            lowest_fingertip_z(T, contact, ROBOTIQ_2F85)[0]
            >= limits.table_top_z + limits.table_clearance_m - 1e-12
        )
        back = -(T[0, :3, 3] - [0.0, 0.0, z]) @ R[:, 0]  # how far it moved back along the approach
        assert -1e-12 <= back <= ROBOTIQ_2F85.fingertip_x_m(contact) - limits.pad_contact_margin_m + 1e-12


def test_table_free_checks_the_whole_gripper_open_and_at_width():
    limits = ExecutionLimits()
    tilt = Rotation.from_euler("x", 60, degrees=True).as_matrix() @ TOP_DOWN  # closing axis tilted
    T = np.concatenate(
        [_grasp(TOP_DOWN, [0, 0, 0.03]), _grasp(TOP_DOWN, [0, 0, 0.01]), _grasp(tilt, [0, 0, 0.03])]
    )
    # Upright at 3 cm clears the table; at 1 cm the pads dip under it; tilted 60 degrees about
    # the approach, the open fingers' outer links (74 mm out) reach below.
    np.testing.assert_array_equal(table_free(T, 0.03, limits, ROBOTIQ_2F85), [True, False, False])


def test_table_height_is_the_lowest_box_point_and_moves_with_the_grasp():
    from hggd_sim.grasp.gripper_collision import gripper_hull_collisions
    from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85

    limits = ExecutionLimits()
    T = _grasp(TOP_DOWN, [0, 0, limits.table_top_z + 0.03])
    # Straight down, the lowest point is the lowest box corner along the approach (-x).
    both = (ROBOTIQ_2F85.boxes(0.03), ROBOTIQ_2F85.boxes(ROBOTIQ_2F85.max_width_m))
    reach = max((b.center[:, 0] + b.half_extent[:, 0]).max() for b in both)
    assert table_height_m(T, 0.03, limits, ROBOTIQ_2F85)[0] == pytest.approx(0.03 - reach)
    # Random poses: the sign agrees with the exact box-table test, and a move by d adds d_z.
    rng = np.random.default_rng(1)
    R = Rotation.random(200, random_state=1).as_matrix()
    z = limits.table_top_z + rng.uniform(0, 0.12, 200)
    T = np.concatenate([_grasp(r, [0, 0, zz]) for r, zz in zip(R, z)])
    height = table_height_m(T, 0.05, limits, ROBOTIQ_2F85)
    hits = gripper_hull_collisions(T, 0.05, [], limits.table_top_z, gripper=ROBOTIQ_2F85).hits_table
    hits |= gripper_hull_collisions(
        T, 0.05, [], limits.table_top_z, opening_m=ROBOTIQ_2F85.max_width_m, gripper=ROBOTIQ_2F85
    ).hits_table
    np.testing.assert_array_equal(height > 0, ~hits)
    assert 0 < hits.sum() < 200
    moved = T.copy()
    moved[:, :3, 3] += [0.01, -0.02, 0.015]
    np.testing.assert_allclose(table_height_m(moved, 0.05, limits, ROBOTIQ_2F85), height + 0.015)


@pytest.mark.parametrize(
    "bad",
    [
        {"max_approach_deg": 0.0},
        {"workspace_xy_m": [[0.0, 0.0], [0.1, 0.0]]},  # two vertices
        {"workspace_xy_m": [[0.0, 0.0], [0.0, 0.1], [0.1, 0.0]]},  # clockwise
        {"workspace_xy_m": [[0.0, 0.0], [0.2, 0.0], [0.2, 0.2], [0.1, 0.05], [0.0, 0.2]]},  # not convex
        {
            "workspace_xy_m": [[1.0, 0.0], [-0.81, 0.59], [0.31, -0.95], [0.31, 0.95], [-0.81, -0.59]]
        },  # a star
        {"table_clearance_m": -0.1},
    ],
)
def test_limits_validate(bad):
    from hggd_sim.config import from_table
    from hggd_sim.errors import ConfigError

    with pytest.raises(ConfigError) as info:
        from_table(ExecutionLimits, bad, "policy.toml", prefix="settings.limits.")
    assert info.value.field == "settings.limits." + next(iter(bad))
