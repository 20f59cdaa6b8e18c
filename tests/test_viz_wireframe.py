"""Gripper wireframe geometry and the score colormap."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hggd_sim.transforms import make_T
from hggd_sim.viz.wireframe import (
    SCORE_COLORMAP,
    grasp_wireframes,
    gripper_wireframe,
    score_colors,
)


def test_wireframe_in_the_grasp_frame():
    fingers, stem = gripper_wireframe(0.06)
    # x approach, y closing: fingers at y = +-0.03, 4 cm long, tips at the centre's depth
    np.testing.assert_allclose(
        fingers,
        [[0.0, 0.03, 0.0], [-0.04, 0.03, 0.0], [-0.04, -0.03, 0.0], [0.0, -0.03, 0.0]],
        atol=1e-15,
    )
    np.testing.assert_allclose(stem, [[-0.04, 0.0, 0.0], [-0.08, 0.0, 0.0]], atol=1e-15)
    fingers, stem = gripper_wireframe(0.02, finger_length_m=0.05, stem_length_m=0.01)
    assert fingers[1, 0] == pytest.approx(-0.05) and stem[1, 0] == pytest.approx(-0.06)


@settings(max_examples=50, deadline=None)
@given(
    quat=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1),
    centre=st.lists(st.floats(-1, 1), min_size=3, max_size=3),
    width=st.floats(0.0, 0.1),
)
def test_world_wireframe_follows_the_grasp_pose(quat, centre, width):
    R = Rotation.from_quat(quat).as_matrix()
    T = make_T(R, np.array(centre))
    fingers, stem = grasp_wireframes(T[None], np.array([width]))
    tips = fingers[0, [0, 3]]
    # the fingertips are width apart along the closing axis, centred on the grasp centre
    np.testing.assert_allclose(tips[0] - tips[1], width * R[:, 1], atol=1e-12)
    np.testing.assert_allclose(tips.mean(axis=0), centre, atol=1e-12)
    # the stem points back against the approach direction
    d = stem[0, 1] - stem[0, 0]
    np.testing.assert_allclose(d / np.linalg.norm(d), -R[:, 0], atol=1e-12)
    # every point is the grasp-frame wireframe mapped by T
    f_local, s_local = gripper_wireframe(width)
    np.testing.assert_allclose(fingers[0], f_local @ R.T + centre, atol=1e-12)
    np.testing.assert_allclose(stem[0], s_local @ R.T + centre, atol=1e-12)


def test_batched_wireframes_keep_each_width():
    T = np.tile(np.eye(4), (3, 1, 1))
    T[:, 0, 3] = [0.0, 1.0, 2.0]
    fingers, stem = grasp_wireframes(T, np.array([0.01, 0.02, 0.08]))
    assert fingers.shape == (3, 4, 3) and stem.shape == (3, 2, 3)
    np.testing.assert_allclose(fingers[:, 0, 1] - fingers[:, 3, 1], [0.01, 0.02, 0.08])
    np.testing.assert_allclose(fingers[:, 0, 0], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="3 poses but 2 widths"):
        grasp_wireframes(T, np.array([0.01, 0.02]))


def test_score_colors_run_low_to_high():
    c = score_colors(np.array([0.2, 0.9, 0.55]))
    assert c.dtype == np.uint8 and c.shape == (3, 3)
    np.testing.assert_array_equal(c[0], SCORE_COLORMAP[0])  # lowest -> the low end
    np.testing.assert_array_equal(c[1], SCORE_COLORMAP[-1])  # highest -> the high end
    np.testing.assert_array_equal(c[2], SCORE_COLORMAP[2])  # midway -> the middle anchor
    # a quarter of the way lies on the second anchor; fixed ends clip
    c = score_colors(np.array([0.25, -1.0, 3.0]), low=0.0, high=1.0)
    np.testing.assert_array_equal(c, SCORE_COLORMAP[[1, 0, -1]])
    # equal scores all get the high end; no scores give no colours
    np.testing.assert_array_equal(score_colors(np.array([0.4, 0.4])), SCORE_COLORMAP[[-1, -1]])
    assert score_colors(np.zeros(0)).shape == (0, 3)
