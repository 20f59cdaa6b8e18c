"""The 2F-85 box model: stated dimensions, and agreement with the simulated Menagerie model."""

from __future__ import annotations

import numpy as np
import pytest

from hggd_sim.grasp.frames import T_GRASP_BASE
from hggd_sim.grasp.gripper import (
    BOX_NAMES,
    FINGERTIP_ADVANCE_M,
    MAX_WIDTH_M,
    PAD_BOXES,
    PAD_SIZE_M,
    PALM_FACE_X_M,
    fingertip_x_m,
    gripper_boxes,
)
from hggd_sim.transforms import apply


def test_pads_sit_at_the_opening_with_the_stated_size():
    for width in (0.0, 0.02, 0.05, MAX_WIDTH_M):
        boxes = gripper_boxes(width)
        right, left = PAD_BOXES
        assert boxes.lower[right, 1] == pytest.approx(width / 2, abs=1e-12)
        assert boxes.upper[left, 1] == pytest.approx(-width / 2, abs=1e-12)
        for pad in PAD_BOXES:
            np.testing.assert_allclose(2 * boxes.half_extent[pad], PAD_SIZE_M, atol=1e-12)
            assert boxes.upper[pad, 0] == pytest.approx(fingertip_x_m(width), abs=1e-12)


def test_fingertip_advances_about_13_mm_while_closing():
    assert fingertip_x_m(MAX_WIDTH_M) == pytest.approx(0.0046, abs=3e-4)
    assert fingertip_x_m(0.0) == pytest.approx(0.0177, abs=3e-4)
    assert FINGERTIP_ADVANCE_M == pytest.approx(0.0134, abs=5e-4)
    widths = np.linspace(0.01, MAX_WIDTH_M, 20)
    assert np.all(np.diff(fingertip_x_m(widths)) < 0), "the tips advance as the jaws close"


def test_open_envelope_matches_the_measured_2f85():
    boxes = gripper_boxes(0.0852)
    lo, hi = boxes.lower.min(axis=0), boxes.upper.max(axis=0)
    # Base frame x +-37.5, y +-74, z -11..150 mm -> grasp x = z - 145, y = y, z = -x.
    np.testing.assert_allclose(lo, [-0.156, -0.0741, -0.0375], atol=1e-3)
    np.testing.assert_allclose(hi, [0.0045, 0.0741, 0.0375], atol=1e-3)
    palm_top = BOX_NAMES.index("palm_top")
    assert boxes.upper[palm_top, 0] == pytest.approx(PALM_FACE_X_M, abs=1e-9)


def test_batched_widths_match_single_calls():
    widths = np.array([0.0, 0.031, 0.085, 0.2])
    batch = gripper_boxes(widths)
    assert batch.center.shape == (4, len(BOX_NAMES), 3)
    for i, width in enumerate(widths):
        np.testing.assert_allclose(batch.center[i], gripper_boxes(width).center, atol=1e-12)
    # Wider than the pads open: clipped to the modelled maximum gap.
    np.testing.assert_allclose(batch.center[3], gripper_boxes(0.0852).center, atol=1e-12)
    assert batch.corners().shape == (4, len(BOX_NAMES), 8, 3)


def _simulated_gripper():
    mujoco = pytest.importorskip("mujoco")
    from hggd_sim.errors import AssetError
    from hggd_sim.robot.menagerie import GRIPPER_XML, menagerie_file

    try:
        path = menagerie_file(GRIPPER_XML)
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
        out.setdefault(body, []).append(apply(T_GRASP_BASE, in_base))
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
        boxes = gripper_boxes(gap)
        # Pads: the model's corners match the simulated pad boxes within the 1.6 degree tilt.
        for body, pad in zip(("right_pad", "left_pad"), PAD_BOXES, strict=True):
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
        boxes = gripper_boxes(gap)
        pick = [i for i, name in enumerate(BOX_NAMES) if name.startswith("right_follower")]
        assert len(pick) == 3
        volume = np.prod(boxes.upper[pick] - boxes.lower[pick], axis=1).sum()
        assert volume <= 1.15 * ConvexHull(link).volume
        tip = BOX_NAMES.index("right_follower_tip")
        beside = link[link[:, 0] >= boxes.lower[tip, 0]]
        assert boxes.upper[tip, 1] <= beside[:, 1].max() + 1.5e-3
