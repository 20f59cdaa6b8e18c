"""The 2F-85 box model: stated dimensions, and agreement with the simulated Menagerie model."""

from __future__ import annotations

import numpy as np
import pytest

from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.transforms import apply


def test_pads_sit_at_the_opening_with_the_stated_size():
    for width in (0.0, 0.02, 0.05, ROBOTIQ_2F85.max_width_m):
        boxes = ROBOTIQ_2F85.boxes(width)
        right, left = ROBOTIQ_2F85.pad_boxes
        assert boxes.lower[right, 1] == pytest.approx(width / 2, abs=1e-12)
        assert boxes.upper[left, 1] == pytest.approx(-width / 2, abs=1e-12)
        for pad in ROBOTIQ_2F85.pad_boxes:
            np.testing.assert_allclose(2 * boxes.half_extent[pad], ROBOTIQ_2F85.pad_size_m, atol=1e-12)
            assert boxes.upper[pad, 0] == pytest.approx(ROBOTIQ_2F85.fingertip_x_m(width), abs=1e-12)


def test_fingertip_advances_about_13_mm_while_closing():
    assert ROBOTIQ_2F85.fingertip_x_m(ROBOTIQ_2F85.max_width_m) == pytest.approx(0.0046, abs=3e-4)
    assert ROBOTIQ_2F85.fingertip_x_m(0.0) == pytest.approx(0.0177, abs=3e-4)
    assert ROBOTIQ_2F85.fingertip_advance_m == pytest.approx(0.0134, abs=5e-4)
    widths = np.linspace(0.01, ROBOTIQ_2F85.max_width_m, 20)
    assert np.all(np.diff(ROBOTIQ_2F85.fingertip_x_m(widths)) < 0), "the tips advance as the jaws close"


def test_open_envelope_matches_the_measured_2f85():
    boxes = ROBOTIQ_2F85.boxes(0.0852)
    lo, hi = boxes.lower.min(axis=0), boxes.upper.max(axis=0)
    # Base frame x +-37.5, y +-74, z -11..150 mm -> grasp x = z - 145, y = y, z = -x.
    np.testing.assert_allclose(lo, [-0.156, -0.0741, -0.0375], atol=1e-3)
    np.testing.assert_allclose(hi, [0.0045, 0.0741, 0.0375], atol=1e-3)
    palm_top = ROBOTIQ_2F85.box_names.index("palm_top")
    assert boxes.upper[palm_top, 0] == pytest.approx(ROBOTIQ_2F85.palm_face_x_m, abs=1e-9)


def test_batched_widths_match_single_calls():
    widths = np.array([0.0, 0.031, 0.085, 0.2])
    batch = ROBOTIQ_2F85.boxes(widths)
    assert batch.center.shape == (4, len(ROBOTIQ_2F85.box_names), 3)
    for i, width in enumerate(widths):
        np.testing.assert_allclose(batch.center[i], ROBOTIQ_2F85.boxes(width).center, atol=1e-12)
    # Wider than the pads open: clipped to the modelled maximum gap.
    np.testing.assert_allclose(batch.center[3], ROBOTIQ_2F85.boxes(0.0852).center, atol=1e-12)
    assert batch.corners().shape == (4, len(ROBOTIQ_2F85.box_names), 8, 3)


def _simulated_gripper():
    mujoco = pytest.importorskip("mujoco")
    from hggd_sim.errors import AssetError
    from hggd_sim.robot.menagerie import menagerie_file

    try:
        path = menagerie_file(ROBOTIQ_2F85.mjcf.xml)
    except AssetError as exc:
        pytest.skip(str(exc))
    model = mujoco.MjModel.from_xml_path(str(path))
    model.opt.gravity[:] = 0.0
    return mujoco, model, mujoco.MjData(model)


def _collision_vertices_in_grasp(mujoco, model, data) -> dict[str, np.ndarray]:
    """Collision-geom vertices (mesh vertices or box corners), grasp frame, per body."""
    base = model.body("base").id
    R_wb, p_wb = data.xmat[base].reshape(3, 3), data.xpos[base]
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    out: dict[str, list[np.ndarray]] = {}
    for g in range(model.ngeom):
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            mesh = model.geom_dataid[g]
            start = model.mesh_vertadr[mesh]
            local = model.mesh_vert[start : start + model.mesh_vertnum[mesh]].astype(float)
        else:
            local = signs * model.geom_size[g]
        world = local @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        in_base = (world - p_wb) @ R_wb
        body = model.body(model.geom_bodyid[g]).name
        out.setdefault(body, []).append(apply(ROBOTIQ_2F85.T_grasp_base(), in_base))
    return {k: np.vstack(v) for k, v in out.items()}


def test_boxes_cover_the_simulated_2f85_over_its_stroke():
    mujoco, model, data = _simulated_gripper()
    for ctrl in (0.0, 50.0, 128.0, 170.0, 255.0):
        mujoco.mj_resetData(model, data)
        data.ctrl[0] = ctrl
        for _ in range(1500):
            mujoco.mj_step(model, data)
        verts = _collision_vertices_in_grasp(mujoco, model, data)
        gap = verts["right_pad"][:, 1].min() - verts["left_pad"][:, 1].max()
        boxes = ROBOTIQ_2F85.boxes(gap)
        # Pads: the model's corners match the simulated pad boxes within the 1.6 degree tilt.
        for body, pad in zip(("right_pad", "left_pad"), ROBOTIQ_2F85.pad_boxes, strict=True):
            np.testing.assert_allclose(verts[body].min(0), boxes.lower[pad], atol=1.2e-3)
            np.testing.assert_allclose(verts[body].max(0), boxes.upper[pad], atol=1.2e-3)
        # Every collision vertex lies inside some box (1 mm tolerance).
        points = np.vstack(list(verts.values()))
        inside = np.all(
            (points[:, None, :] >= boxes.lower - 1e-3) & (points[:, None, :] <= boxes.upper + 1e-3),
            axis=-1,
        ).any(axis=1)
        assert inside.all(), f"ctrl {ctrl}: {np.count_nonzero(~inside)} vertices outside"


def test_the_follower_boxes_follow_the_link():
    # The follower is three boxes along the approach: together they hold at most 15 % more
    # than the link's hull (one box around it held 72 % more), and beside the fingertips,
    # where the link is narrow, they reach no more than 1.5 mm past it.
    from scipy.spatial import ConvexHull

    mujoco, model, data = _simulated_gripper()
    for ctrl in (0.0, 255.0):
        mujoco.mj_resetData(model, data)
        data.ctrl[0] = ctrl
        for _ in range(1500):
            mujoco.mj_step(model, data)
        verts = _collision_vertices_in_grasp(mujoco, model, data)
        link = verts["right_follower"]
        gap = verts["right_pad"][:, 1].min() - verts["left_pad"][:, 1].max()
        boxes = ROBOTIQ_2F85.boxes(gap)
        pick = [i for i, name in enumerate(ROBOTIQ_2F85.box_names) if name.startswith("right_follower")]
        assert len(pick) == 3
        volume = np.prod(boxes.upper[pick] - boxes.lower[pick], axis=1).sum()
        assert volume <= 1.15 * ConvexHull(link).volume
        tip = ROBOTIQ_2F85.box_names.index("right_follower_tip")
        beside = link[link[:, 0] >= boxes.lower[tip, 0]]
        assert boxes.upper[tip, 1] <= beside[:, 1].max() + 1.5e-3


def test_the_model_is_checked_and_a_second_gripper_is_what_the_checks_receive():
    from dataclasses import replace

    from hggd_sim.grasp.gripper_collision import gripper_hull_collisions

    assert ROBOTIQ_2F85.digest == "e193e2050f75"  # the hash of the measured numbers above
    with pytest.raises(ValueError, match="pad_boxes"):
        replace(ROBOTIQ_2F85, pad_boxes=(0, len(ROBOTIQ_2F85.box_names)))
    with pytest.raises(ValueError, match="max_width_m"):
        replace(ROBOTIQ_2F85, max_width_m=0.09)

    def reach_10_mm_further(width):
        lower, upper = ROBOTIQ_2F85.box_geometry(width)
        return lower, upper + np.array([0.01, 0.0, 0.0])

    longer = replace(ROBOTIQ_2F85, name="longer", box_geometry=reach_10_mm_further)
    T = np.eye(4)[None]
    T[0, :3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # approach straight down
    T[0, 2, 3] = 0.1  # open, the 2F-85's tips reach z = 0.0954; the longer ones 0.0854
    assert gripper_hull_collisions(T, 0.085, [], 0.09, gripper=ROBOTIQ_2F85).collision_free[0]
    assert not gripper_hull_collisions(T, 0.085, [], 0.09, gripper=longer).collision_free[0]
