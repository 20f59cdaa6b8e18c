"""Gripper collision checks: HGGD point-cloud check and exact box-vs-hull SAT."""

from __future__ import annotations

import time

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from hggd_sim.grasp import gripper_collision
from hggd_sim.grasp.gripper_collision import (
    FingerBoxSpec,
    gripper_hull_collisions,
    point_cloud_collisions,
)
from hggd_sim.grasp.hulls import HullSet, boxes_hit_hull
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.transforms import make_T

# A top-down grasp: approach world -z, closing world y, height (x cross y) world +x.
R_TOP_DOWN = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def _top_down(center) -> np.ndarray:
    return make_T(R_TOP_DOWN, np.asarray(center, dtype=float))


def _box_vertices(extents, center=(0, 0, 0), R=None) -> np.ndarray:
    R = np.eye(3) if R is None else R
    return trimesh.creation.box(extents).vertices @ R.T + np.asarray(center, dtype=float)


# ---------------------------------------------------------------------- point cloud


def _cube_points(center, size, n=2000, seed=0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-size / 2, size / 2, (n, 3)) + center


def test_point_cloud_grasp_around_a_small_cube_is_free_with_points_between():
    cube = _cube_points([0, 0, 0.02], 0.03)  # 3 cm cube
    T = _top_down([0, 0, 0.02])[None]
    res = point_cloud_collisions(T, 0.06, cube, FingerBoxSpec(tip_x_m=0.01), gripper=ROBOTIQ_2F85)
    assert res.collision_free[0]
    # Points between: |y| <= 3 cm covers the cube's y span, x in [-3, 1] cm, |z| <= 5 mm.
    q = cube - [0, 0, 0.02]
    expected = np.count_nonzero(
        (np.abs(q[:, 0]) <= 0.005) & (-q[:, 2] >= -0.03) & (-q[:, 2] <= 0.01) & (np.abs(q[:, 1]) <= 0.03)
    )
    assert res.points_between[0] == expected > 2
    assert res.accepted()[0]


def test_point_cloud_regions_each_cause_a_collision():
    T = _top_down([0, 0, 0.0])[None]
    spec = FingerBoxSpec(tip_x_m=0.0)
    width = 0.04
    # grasp frame (x approach, y closing, z height) -> world for this pose
    to_world = T[0, :3, :3]
    cases = {
        "right finger": ([-0.02, 0.025, 0.0], False),
        "left finger": ([-0.02, -0.025, 0.0], False),
        "corridor": ([-0.07, 0.0, 0.0], False),
        "behind corridor": ([-0.095, 0.0, 0.0], True),
        "beside finger": ([-0.02, 0.035, 0.0], True),
        "above fingers": ([-0.02, 0.025, 0.006], True),
        "past the tips": ([0.001, 0.025, 0.0], True),
        "between": ([-0.02, 0.0, 0.0], True),
    }
    for name, (q, free) in cases.items():
        res = point_cloud_collisions(T, width, (to_world @ q)[None], spec, gripper=ROBOTIQ_2F85)
        assert res.collision_free[0] == free, name
        assert res.points_between[0] == (1 if name == "between" else 0), name


def test_point_cloud_batch_matches_single_grasps_and_2f85_spec(monkeypatch):
    rng = np.random.default_rng(1)
    R = Rotation.random(50, random_state=rng).as_matrix()
    T = make_T(R, rng.uniform(-0.05, 0.05, (50, 3)))
    widths = rng.uniform(0.02, 0.085, 50)
    points = rng.uniform(-0.1, 0.1, (300, 3))
    for spec in (FingerBoxSpec(), FingerBoxSpec.for_gripper(ROBOTIQ_2F85)):
        batch = point_cloud_collisions(T, widths, points, spec, grasps_per_batch=7, gripper=ROBOTIQ_2F85)
        for i in range(0, 50, 7):
            one = point_cloud_collisions(T[i : i + 1], widths[i], points, spec, gripper=ROBOTIQ_2F85)
            assert one.collision_free[0] == batch.collision_free[i]
            assert one.points_between[0] == batch.points_between[i]
        assert 0 < batch.collision_free.sum() < 50
    # A large cloud gets smaller batches (at most PAIRS_PER_BATCH pairs): the same answers.
    monkeypatch.setattr(gripper_collision, "PAIRS_PER_BATCH", 2 * len(points))
    capped = point_cloud_collisions(
        T, widths, points, FingerBoxSpec.for_gripper(ROBOTIQ_2F85), gripper=ROBOTIQ_2F85
    )
    np.testing.assert_array_equal(capped.collision_free, batch.collision_free)
    np.testing.assert_array_equal(capped.points_between, batch.points_between)
    empty = point_cloud_collisions(np.zeros((0, 4, 4)), 0.05, points, gripper=ROBOTIQ_2F85)
    assert empty.collision_free.shape == (0,)


def test_point_cloud_shifts_match_the_moved_grasps():
    rng = np.random.default_rng(2)
    R = Rotation.random(40, random_state=rng).as_matrix()
    T = make_T(R, rng.uniform(-0.03, 0.03, (40, 3)))
    widths = rng.uniform(0.02, 0.085, 40)
    points = rng.uniform(-0.08, 0.08, (120, 3))
    shifts = np.array([[0.0, 0.0], [-0.005, 0.0], [0.0, 0.01], [-0.01, -0.005]])
    spec = FingerBoxSpec.for_gripper(ROBOTIQ_2F85)
    both = point_cloud_collisions(
        T, widths, points, spec, grasps_per_batch=9, shifts_m=shifts, gripper=ROBOTIQ_2F85
    )
    assert both.collision_free.shape == both.points_between.shape == (40, 4)
    for k, (dx, dy) in enumerate(shifts):
        moved = T.copy()
        moved[:, :3, 3] += dx * T[:, :3, 0] + dy * T[:, :3, 1]
        one = point_cloud_collisions(moved, widths, points, spec, gripper=ROBOTIQ_2F85)
        np.testing.assert_array_equal(both.collision_free[:, k], one.collision_free)
        np.testing.assert_array_equal(both.points_between[:, k], one.points_between)
    # The moves change the answers, so the test above compares something.
    assert (both.collision_free != both.collision_free[:, :1]).any()
    assert (both.points_between != both.points_between[:, :1]).any()


# ---------------------------------------------------------------------- exact SAT


def _grasp_on_box(width, depth=0.0):
    """A top-down grasp closing across a 4 x 4 x 6 cm box standing on the table at z=0."""
    box = _box_vertices([0.04, 0.04, 0.06], center=[0, 0, 0.03])
    # centre 1 cm below the box top, plus `depth` further down
    T = _top_down([0.0, 0.0, 0.05 - depth])[None]
    return T, width, [box]


def test_gripper_around_a_box_collides_only_when_it_should():
    T, width, hulls = _grasp_on_box(0.05)
    assert gripper_hull_collisions(T, width, hulls, table_top_z=0.0, gripper=ROBOTIQ_2F85).collision_free[0]
    # Too narrow: the pads sit inside the box.
    res = gripper_hull_collisions(T, 0.035, hulls, table_top_z=0.0, gripper=ROBOTIQ_2F85)
    assert not res.collision_free[0]
    assert set(np.flatnonzero(res.colliding_boxes[0])) >= set(ROBOTIQ_2F85.pad_boxes)
    # Too deep: the palm face (55 mm behind the centre) reaches the box top (1 cm above).
    T_deep, _, _ = _grasp_on_box(0.05, depth=0.046)  # palm face 1 mm below the top
    res = gripper_hull_collisions(T_deep, 0.05, hulls, gripper=ROBOTIQ_2F85)
    assert not res.collision_free[0]
    assert res.colliding_boxes[0, ROBOTIQ_2F85.box_names.index("palm_top")]
    # Fully open for the approach: the pads clear the box as well.
    assert gripper_hull_collisions(T, 0.05, hulls, opening_m=0.085, gripper=ROBOTIQ_2F85).collision_free[0]


def test_broad_phase_drops_no_contact():
    rng = np.random.default_rng(4)
    hulls = [rng.normal(size=(10, 3)) * 0.02 + rng.uniform(-0.15, 0.15, 3) for _ in range(8)]
    n = 60
    T = make_T(Rotation.random(n, random_state=rng).as_matrix(), rng.uniform(-0.15, 0.15, (n, 3)))
    width = rng.uniform(0.0, 0.085, n)
    res = gripper_hull_collisions(T, width, hulls, gripper=ROBOTIQ_2F85)
    boxes = ROBOTIQ_2F85.boxes(width)
    hull_set = HullSet.from_vertices(hulls)
    n_boxes = len(ROBOTIQ_2F85.box_names)
    g = np.repeat(np.arange(n), n_boxes)
    center_w = np.einsum("nij,nbj->nbi", T[:, :3, :3], boxes.center) + T[:, None, :3, 3]
    for k, hull in enumerate(hull_set.hulls):
        every = boxes_hit_hull(
            T[g, :3, :3], center_w.reshape(-1, 3), boxes.half_extent.reshape(-1, 3), hull
        ).reshape(n, n_boxes)
        np.testing.assert_array_equal(res.colliding_hulls[:, k], every.any(axis=1))
    assert 0 < res.collision_free.sum() < n


def test_table_plane():
    # Approach straight down; the fingertips are 4.5-17.7 mm ahead of the centre.
    T = _top_down([0.3, 0.0, 0.02])[None]
    assert gripper_hull_collisions(T, 0.085, [], table_top_z=0.0, gripper=ROBOTIQ_2F85).collision_free[0]
    res = gripper_hull_collisions(T, 0.085, [], table_top_z=0.016, gripper=ROBOTIQ_2F85)
    assert res.hits_table[0] and not res.collision_free[0]
    # Closed to 1 cm the tips advance past 1.6 cm and reach the table at 0.
    res = gripper_hull_collisions(T, 0.01, [], table_top_z=0.003, gripper=ROBOTIQ_2F85)
    assert res.hits_table[0]
    # Approaching horizontally 10 cm above the table: clear.
    R = np.column_stack([[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert gripper_hull_collisions(
        make_T(R, [0, 0, 0.1])[None], 0.05, [], 0.0, gripper=ROBOTIQ_2F85
    ).collision_free[0]
    assert not gripper_hull_collisions(
        make_T(R, [0, 0, 0.03])[None], 0.05, [], 0.0, gripper=ROBOTIQ_2F85
    ).collision_free[0]


def test_hull_check_speed_2000_grasps_60_hulls():
    rng = np.random.default_rng(0)
    hulls = [
        rng.uniform([-0.2, -0.2, 0.02], [0.2, 0.2, 0.1]) + rng.normal(size=(32, 3)) * 0.015 for _ in range(60)
    ]
    hull_set = HullSet.from_vertices(hulls)
    n = 2000
    T = make_T(
        Rotation.random(n, random_state=rng).as_matrix(),
        rng.uniform([-0.2, -0.2, 0.02], [0.2, 0.2, 0.15], (n, 3)),
    )
    start = time.perf_counter()
    res = gripper_hull_collisions(
        T, rng.uniform(0.02, 0.085, n), hull_set, table_top_z=0.0, gripper=ROBOTIQ_2F85
    )
    elapsed = time.perf_counter() - start
    assert res.colliding_hulls.shape == (n, 60)
    assert elapsed < 3.0, f"{elapsed:.2f} s"  # about 0.5 s measured on 2 shared cores
