"""The robot assembly options and the home pose (hggd_sim.robot.arm)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.robot.arm import PREFIX, RobotPlacement, attach_robot, pinch_site, set_home
from hggd_sim.robot.box_scene import box_scene

#: Half fields of view of the observation camera, degrees (vertical 42, horizontal 69).
HALF_FOV_V, HALF_FOV_H = 21.0, 34.5


@pytest.fixture(scope="module")
def scene():
    return box_scene([])


def robot_vertices(model: mujoco.MjModel, data: mujoco.MjData, moving_only: bool) -> np.ndarray:
    """(V, 3) world positions of every mesh vertex of the robot."""
    fixed = {PREFIX + "base"}
    points = []
    for g in range(model.ngeom):
        body = model.body(model.geom_bodyid[g]).name
        if not body.startswith(PREFIX) or model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        if moving_only and body in fixed:
            continue
        mesh = model.geom_dataid[g]
        start = model.mesh_vertadr[mesh]
        v = model.mesh_vert[start : start + model.mesh_vertnum[mesh]]
        points.append(v @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
    return np.concatenate(points)


def frustum_margin_deg(points: np.ndarray, eye: np.ndarray) -> float:
    """Smallest angle by which the points lie outside a camera looking at the origin."""
    forward = -eye / np.linalg.norm(eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    v = points - eye
    depth = v @ forward
    h = np.degrees(np.arctan2(v @ right, depth))
    vert = np.degrees(np.arctan2(v @ down, depth))
    margin = np.maximum(np.abs(h) - HALF_FOV_H, np.abs(vert) - HALF_FOV_V)
    margin[depth <= 0] = 90.0
    return float(margin.min())


@pytest.mark.parametrize("eye", [(0.35, 0.0, 0.60), (0.42, 0.0, 0.52)])
def test_home_pose_is_outside_the_camera_view(scene, eye) -> None:
    model, data = scene
    set_home(model, data, RobotPlacement(), ROBOTIQ_2F85)
    eye = np.array(eye)
    # Every moving link clears the frustum by more than 5 degrees (the gripper by more
    # than 12); the fixed base only just (home_q cannot move it), but is outside too.
    assert frustum_margin_deg(robot_vertices(model, data, moving_only=True), eye) > 5.0
    assert frustum_margin_deg(robot_vertices(model, data, moving_only=False), eye) > 1.0
    # Sanity check of the geometry: the workspace corners are inside the view.
    corners = np.array([[x, y, 0.0] for x in (-0.15, 0.15) for y in (-0.15, 0.15)])
    assert frustum_margin_deg(corners, eye) < -5.0


def test_home_pinch_points_down_beside_the_workspace(scene) -> None:
    model, data = scene
    set_home(model, data, RobotPlacement(), ROBOTIQ_2F85)
    site = model.site(pinch_site(ROBOTIQ_2F85)).id
    np.testing.assert_allclose(data.site_xpos[site], (-0.265, 0.134, 0.309), atol=2e-3)
    approach = data.site_xmat[site].reshape(3, 3)[:, 2]
    assert approach[2] < -0.999


@pytest.mark.parametrize("gravcomp", [True, False])
def test_gravcomp_option(gravcomp: bool) -> None:
    spec = mujoco.MjSpec()
    attach_robot(spec, RobotPlacement(), ROBOTIQ_2F85, gravcomp=gravcomp)
    model = spec.compile()
    robot = [b for b in range(model.nbody) if model.body(b).name.startswith(PREFIX)]
    assert len(robot) == 21
    np.testing.assert_array_equal(model.body_gravcomp[robot], 1.0 if gravcomp else 0.0)
    # Holding home for 0.5 s: with compensation the servos do not sag.
    data = mujoco.MjData(model)
    set_home(model, data, RobotPlacement(), ROBOTIQ_2F85)
    mujoco.mj_step(model, data, 250)
    sag = np.abs(data.qpos[:6] - np.array(RobotPlacement().home_q)).max()
    assert (sag < 1e-4) if gravcomp else (sag > 5e-3)
