"""Cloud points inside the exact 2F-85 boxes."""

from __future__ import annotations

import numpy as np
import pytest

from hggd_sim.detectors.gripper_cloud import FINGER_BOXES, gripper_box_point_counts, occluded_finger_points
from hggd_sim.grasp.gripper import BOX_NAMES, gripper_boxes
from hggd_sim.transforms import make_T

TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def test_points_in_each_box_count_and_points_between_the_jaws_do_not():
    T = make_T(TOP_DOWN, [0.1, -0.2, 0.3])
    boxes = gripper_boxes(0.085)
    centers_world = boxes.center @ TOP_DOWN.T + T[:3, 3]
    between = T[:3, 3] + np.array([0.0, 0.02, -0.01])  # grasp frame (0.01, 0.02, 0): inside the jaws
    counts = gripper_box_point_counts(T[None], 0.085, np.vstack([centers_world, between]))
    assert counts[0] == len(BOX_NAMES)
    assert gripper_box_point_counts(T[None], 0.085, between[None])[0] == 0


def test_the_open_fingers_reach_further_out_than_the_pads():
    T = make_T(TOP_DOWN, [0.0, 0.0, 0.0])[None]
    # 60 mm out along the closing axis, 45 mm behind the pinch point: in the open gripper's
    # follower link near its top, well outside the pad (ends 50.5 mm out).
    point = np.array([[0.0, 0.060, 0.045]])
    assert gripper_box_point_counts(T, 0.085, point)[0] == 1
    assert gripper_box_point_counts(T, 0.02, point)[0] == 0  # closed, the links are inside
    # 65 mm out beside the fingertips (10 mm behind the pinch point): the follower is at most
    # 57 mm out there; a single box around the whole link counted this point.
    assert gripper_box_point_counts(T, 0.085, np.array([[0.0, 0.065, 0.010]]))[0] == 0


def test_matches_a_brute_force_count():
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.2, 0.2, (3000, 3))
    R = np.linalg.qr(rng.normal(size=(5, 3, 3)))[0]
    R[np.linalg.det(R) < 0, :, 0] *= -1
    T = make_T(R, rng.uniform(-0.05, 0.05, (5, 3)))
    widths = np.array([0.0, 0.02, 0.05, 0.07, 0.085])
    counts = gripper_box_point_counts(T, widths, points, grasps_per_batch=2)
    for i in range(5):
        q = (points - T[i, :3, 3]) @ T[i, :3, :3]
        b = gripper_boxes(widths[i])
        inside = np.all((q[:, None] >= b.lower) & (q[:, None] <= b.upper), axis=2).any(axis=1)
        assert counts[i] == inside.sum()
    assert counts.sum() > 0
    # Only the fingers, each grown by 5 mm on every side.
    fingers = [BOX_NAMES.index(name) for name in FINGER_BOXES]
    grown = gripper_box_point_counts(T, widths, points, names=FINGER_BOXES, inflate_m=0.005)
    for i in range(5):
        q = (points - T[i, :3, 3]) @ T[i, :3, :3]
        b = gripper_boxes(widths[i])
        lo, hi = b.lower[fingers] - 0.005, b.upper[fingers] + 0.005
        assert grown[i] == np.all((q[:, None] >= lo) & (q[:, None] <= hi), axis=2).any(axis=1).sum()
    assert grown.sum() > 0


# A camera 1 m above the table looking straight down (camera y = world -y).
K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 180.0], [0.0, 0.0, 1.0]])
T_WC = make_T(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 1.0])
# Top-down grasps closing along world x (grasp z = world -y).
DOWN = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


def _depth(top_z: float, half_width_m: float | None = None) -> np.ndarray:
    """A box top at ``top_z`` (over |x| <= half_width_m, or everywhere), the table elsewhere."""
    depth = np.full((360, 640), 1.0, dtype=np.float32)
    u = np.arange(640)
    if half_width_m is None:
        depth[:] = 1.0 - top_z
    else:
        x = (u - 320.0) / 500.0 * (1.0 - top_z)  # world x of each column at the box top
        depth[:, np.abs(x) <= half_width_m] = 1.0 - top_z
    return depth


def test_fingers_just_behind_the_seen_surface_are_in_the_object():
    def hidden(centre_z, depth, width=0.04):
        T = make_T(DOWN, [0.0, 0.0, centre_z])[None]
        return occluded_finger_points(T, width, depth, K, T_WC, band_m=0.025)[0]

    top = _depth(0.3)
    assert hidden(0.29, top) > 0  # the pads reach 1-2.4 cm under the top: inside the box
    assert hidden(0.33, top) == 0  # above the top: seen free space
    assert hidden(0.20, top) == 0  # 4.5 cm and more under the top: past the band
    assert hidden(-0.01, _depth(0.0)) == 0  # under the table: the table check's business
    # Fingers around a 40 mm block: inside it when closed, beside it when open wide.
    block = _depth(0.3, half_width_m=0.02)
    assert hidden(0.29, block, width=0.02) > 0 and hidden(0.29, block, width=0.085) == 0


def _opening_host(**settings):
    """An HGGD detector without its network: only the opening search is exercised."""
    from hggd_sim.detectors.hggd.detector import HggdSettings, _CheckpointDetector

    host = _CheckpointDetector.__new__(_CheckpointDetector)
    host.settings = HggdSettings(**settings)
    return host


def _choose(host, obs, T, opening, points):
    """The grasps whose fingers are clear fully open, each at its chosen opening."""
    from scipy.spatial import cKDTree

    tree, opening = cKDTree(points), np.asarray(opening, dtype=np.float64)
    clear = host._fingers_clear(obs, T, np.full(len(T), 0.085), points, tree)
    return T[clear], host._choose_opening(obs, T[clear], opening[clear], points, tree)


def test_hggd_opens_a_grasp_past_the_unseen_back_of_an_object():
    from types import SimpleNamespace

    obs = SimpleNamespace(depth_m=_depth(0.3, half_width_m=0.02), K=K, T_world_camera=T_WC)
    T = np.stack([make_T(DOWN, [0.0, 0.0, 0.29]), make_T(DOWN, [0.0, 0.0, 0.29])])
    host = _opening_host(occlusion_band_m=0.025)
    far = np.array([[1.0, 1.0, 1.0]])  # no observed point near the gripper
    T_out, opening = _choose(host, obs, T, [0.02, 0.085], far)
    assert len(T_out) == 2 and 0.02 < opening[0] < 0.085 and opening[1] == 0.085
    # Under a wide box top no opening gets the fingers out: the grasp is dropped.
    obs.depth_m = _depth(0.3)
    assert len(_choose(host, obs, T, [0.02, 0.085], far)[0]) == 0


def test_hggd_keeps_its_fingers_clear_of_the_observed_points():
    from types import SimpleNamespace

    obs = SimpleNamespace(depth_m=_depth(0.0), K=K, T_world_camera=T_WC)
    T = make_T(DOWN, [0.0, 0.0, 0.05])[None]
    # A 42 mm block's side faces (world x = +-21 mm) beside the pads' inner faces.
    z = np.linspace(0.04, 0.06, 5)
    faces = np.array([[sx * 0.021, 0.0, zz] for sx in (-1, 1) for zz in z])
    host = _opening_host(finger_clearance_m=0.005)
    _, opening = _choose(host, obs, T, [0.04], faces)
    # At 40 and 50 mm the faces are within 5 mm of the pads; 60 mm leaves them 9 mm.
    assert opening[0] == pytest.approx(0.06)
    assert _choose(_opening_host(finger_clearance_m=0.0), obs, T, [0.04], faces)[1][0] == 0.04
    # A point 3 mm beside the fully open pad's outer face (50.5 mm out), 4 mm in front of
    # the pinch point (clear of the follower link), blocks the approach.
    beside = np.vstack([faces, [0.0535, 0.0, 0.046]])
    assert len(_choose(host, obs, T, [0.04], beside)[0]) == 0
    assert len(_choose(_opening_host(finger_clearance_m=0.002), obs, T, [0.04], beside)[0]) == 1


def test_repair_moves_are_a_grid_nearest_first():
    from hggd_sim.detectors.hggd.detector import repair_moves

    moves = repair_moves(0.01, 0.005)
    assert moves[:3] == [(0.005, 0.0), (0.0, 0.005), (0.0, -0.005)]
    assert len(moves) == 3 * 3 - 1 and (0.0, 0.0) not in moves
    assert np.all(np.diff([np.hypot(*m) for m in moves]) >= -1e-12)
    assert repair_moves(0.0, 0.0) == [] and repair_moves(0.0, 0.01)[-1] == (0.0, -0.01)


def test_hggd_repairs_a_grasp_by_moving_it_off_the_observed_points():
    from types import SimpleNamespace

    from scipy.spatial import cKDTree

    obs = SimpleNamespace(depth_m=_depth(0.0), K=K, T_world_camera=T_WC)
    # A 40 mm grasp, pinch point at z = 0.05, over a 24 mm block top (z = 0.06) between its
    # jaws. A thin post stands at world x = 45 mm, inside the fully open right pad (42.5 to
    # 50.5 mm out, its tip 4.6 mm past the pinch point) but outside it at 40 mm.
    g = np.linspace(-0.012, 0.012, 5)
    top = np.array([[x, y, 0.06] for x in g for y in g])
    T = make_T(DOWN, [0.0, 0.0, 0.05])[None]
    width = np.array([0.04])

    def repaired(post_top_z, **settings):
        post = np.array([[0.045, 0.0, z] for z in np.arange(0.046, post_top_z + 1e-9, 0.002)])
        points = np.vstack([top, post])
        host, tree = _opening_host(**settings), cKDTree(points)
        ok = host._cloud_clear(obs, T, width, points, tree)
        assert not ok[0]  # the post blocks the approach
        moved, ok = host._repair(obs, T, width, np.ones(1), ok, points, tree)
        return ok[0], moved[0, :3, 3]

    assert not repaired(0.05)[0]  # no move allowed
    # The post reaches 4 mm past the pinch point: 5 mm back (up), the fingertips clear it.
    ok, at = repaired(0.05, repair_back_m=0.015)
    assert ok and np.allclose(at, [0.0, 0.0, 0.055])
    # 5 mm sideways towards it, the open pad passes outside it (the post is between the jaws).
    ok, at = repaired(0.05, repair_side_m=0.01)
    assert ok and np.allclose(at, [0.005, 0.0, 0.05])
    # A post 12 mm taller needs 20 mm back, which would leave the contacts (the 30 mm contact
    # width, 17 mm behind the fingertips) off the pads: refused however far back is allowed.
    assert not repaired(0.062, repair_back_m=0.03)[0]


def test_hggd_falls_back_to_the_checked_grasps_when_the_finger_checks_leave_none():
    from types import SimpleNamespace

    from hggd_sim.detectors.base import StageTimer
    from hggd_sim.transforms import invert

    # Two 50 mm grasps, each over a 40 mm block top (z = 0.1) in the cloud, nothing at the
    # pads: A at x = 0, B at x = 0.15. The depth image puts a surface at z = 0.13 over A
    # (|x| <= 5 cm), so that A's fingers (up to 37.5 mm above their tips) lie in the 1.5 cm
    # band behind it at every opening; B's fingers are in front of the table, in view.
    g = np.linspace(-0.02, 0.02, 9)
    top = np.array([[x0 + x, y, 0.1] for x0 in (0.0, 0.15) for x in g for y in g])
    T_CW = invert(T_WC)
    cloud_camera = top @ T_CW[:3, :3].T + T_CW[:3, 3]
    obs = SimpleNamespace(depth_m=_depth(0.13, half_width_m=0.05), K=K, T_world_camera=T_WC)
    T = np.stack([make_T(DOWN, [x0, 0.0, 0.095]) for x0 in (0.0, 0.15)])

    def centres_x(**settings):
        host = _opening_host(**settings)
        found = host._finish(obs, T, np.array([0.05, 0.05]), np.array([0.9, 0.8]), StageTimer(), cloud_camera)
        assert np.allclose(found.width_m, 0.07)  # 50 mm + the 20 mm margin, wide enough
        return sorted(np.round(found.centers[:, 0], 3))

    assert centres_x() == [0.0, 0.15]
    assert centres_x(occlusion_band_m=0.015) == [0.15]
    # The band leaves B, so the fallback does not bring A back.
    assert centres_x(occlusion_band_m=0.015, fallback_to_unchecked=True) == [0.15]
    # A surface over both: the band leaves nothing; the fallback returns both as checked.
    obs.depth_m = _depth(0.13)
    assert centres_x(occlusion_band_m=0.015) == []
    assert centres_x(occlusion_band_m=0.015, fallback_to_unchecked=True) == [0.0, 0.15]


def test_moved_grasps_rank_after_every_grasp_that_passed_in_place():
    from types import SimpleNamespace

    from hggd_sim.detectors.base import StageTimer
    from hggd_sim.detectors.hggd.detector import rank_moved_last
    from hggd_sim.transforms import invert

    ranks = rank_moved_last(np.array([0.9, 0.2, 0.6]), np.array([True, False, True]))
    assert np.allclose(ranks, [0.45, 0.6, 0.3])
    # Two 40 mm grasps over 24 mm block tops (z = 0.06): A at x = 0 with a post at x = 45 mm
    # inside its fully open right pad (it passes only moved 5 mm sideways), B at x = 0.15,
    # clear where the network put it, with the lower score.
    g = np.linspace(-0.012, 0.012, 5)
    top = np.array([[x0 + x, y, 0.06] for x0 in (0.0, 0.15) for x in g for y in g])
    post = np.array([[0.045, 0.0, z] for z in np.arange(0.046, 0.05 + 1e-9, 0.002)])
    T_CW = invert(T_WC)
    cloud = np.vstack([top, post])
    cloud_camera = cloud @ T_CW[:3, :3].T + T_CW[:3, 3]
    obs = SimpleNamespace(depth_m=_depth(0.0), K=K, T_world_camera=T_WC)
    T = np.stack([make_T(DOWN, [x0, 0.0, 0.05]) for x0 in (0.0, 0.15)])

    def ranked(**settings):
        host = _opening_host(repair_side_m=0.005, **settings)
        found = host._finish(obs, T, np.array([0.04, 0.04]), np.array([0.9, 0.5]), StageTimer(), cloud_camera)
        return np.round(found.centers[:, 0], 3).tolist(), np.round(found.score, 3).tolist()

    assert ranked() == ([0.005, 0.15], [0.9, 0.5])
    assert ranked(rank_moved_last=True) == ([0.15, 0.005], [0.75, 0.45])


def _disc(radius_m: float, z: float, step_m: float = 0.002) -> np.ndarray:
    """Observed points on a horizontal disc (the top of an upside-down cup) about the origin."""
    g = np.arange(-radius_m, radius_m + 1e-9, step_m)
    xy = np.array([(x, y) for x in g for y in g if x * x + y * y <= radius_m**2])
    return np.column_stack([xy, np.full(len(xy), z)])


def test_a_grasp_near_the_edge_of_an_object_slides_towards_its_middle():
    from scipy.spatial import cKDTree

    from hggd_sim.detectors.hggd.detector import centring_shifts

    # An 80 mm disc at z = 0.06, top-down grasps 1 cm into it closing along world x; grasp z
    # is world -y, so a chord 30 mm off the axis (world y = 0.03) must slide by +z.
    disc = _disc(0.04, 0.06)
    tree = cKDTree(disc)

    def shift(y0: float, points=disc, tree=tree) -> float:
        T = make_T(DOWN, [0.0, y0, 0.05])[None]
        return float(centring_shifts(T, np.array([0.08]), points, tree, 0.03, 0.01)[0])

    # The disc ends 10 mm inside the 30 mm window on one side: the middle of the seen extent
    # is 10 mm from the grasp, towards the axis.
    assert shift(0.03) == pytest.approx(0.01, abs=1e-3)
    assert shift(-0.03) == pytest.approx(-0.01, abs=1e-3)
    assert shift(0.035) == pytest.approx(0.01)  # 12.5 mm asked, 10 mm at most
    assert shift(0.0) == 0.0  # across the diameter: the disc runs past both ends of the window
    assert shift(0.012) == 0.0  # it ends only 2 mm inside the window: a 1 mm slide is not made
    bar = disc[np.abs(disc[:, 1]) <= 0.006]  # a 12 mm bar: it ends inside on both sides
    assert shift(0.002, bar, cKDTree(bar)) == 0.0
    assert shift(0.2) == 0.0  # nothing between the pads


def test_the_centring_setting_moves_the_returned_grasp_and_only_when_it_passes_there():
    from types import SimpleNamespace

    from hggd_sim.detectors.base import StageTimer
    from hggd_sim.transforms import invert

    disc = _disc(0.04, 0.06)
    T_CW = invert(T_WC)
    obs = SimpleNamespace(depth_m=_depth(0.0), K=K, T_world_camera=T_WC)
    T = make_T(DOWN, [0.0, 0.03, 0.05])[None]

    def centre_y(cloud, **settings):
        host = _opening_host(**settings)
        camera = cloud @ T_CW[:3, :3].T + T_CW[:3, 3]
        found = host._finish(obs, T, np.array([0.08]), np.array([0.9]), StageTimer(), camera)
        assert len(found) == 1
        return round(float(found.centers[0, 1]), 4)

    assert centre_y(disc) == 0.03
    assert centre_y(disc, centre_window_m=0.03) == 0.02
    # A post where the slid grasp's right finger would be: the grasp stays where it passed.
    post = np.array([[0.045, 0.012, z] for z in np.arange(0.04, 0.07, 0.002)])
    assert centre_y(np.vstack([disc, post]), centre_window_m=0.03) == 0.03
