"""Camera conventions, intrinsics, rendering and back-projection."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hggd_sim.render.camera import (
    CameraSpec,
    look_at,
    mujoco_from_opencv_camera,
    opencv_from_mujoco_camera,
)
from hggd_sim.render.pointcloud import depth_to_points, depth_to_world_points
from hggd_sim.render.renderer import RGBDRenderer
from hggd_sim.scene import names
from hggd_sim.scene.builder import build_spec
from hggd_sim.scene.physics import PhysicsOptions
from hggd_sim.transforms import apply, invert


def test_default_intrinsics_match_a_d435_at_640x360():
    cam = CameraSpec()
    K = cam.K
    assert K[0, 0] == K[1, 1] == pytest.approx(463.0)
    assert (K[0, 2], K[1, 2]) == (319.5, 179.5)
    assert cam.fovy_deg == pytest.approx(42.5, abs=0.1)


@settings(max_examples=50, deadline=None)
@given(
    eye=st.tuples(*[st.floats(-1, 1)] * 2, st.floats(0.2, 1.5)),
    target=st.tuples(*[st.floats(-0.2, 0.2)] * 2, st.just(0.0)),
)
def test_look_at_points_opencv_z_at_the_target_with_y_down(eye, target):
    T = look_at(np.array(eye), np.array(target))
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) == pytest.approx(1.0)
    d = np.subtract(target, eye)
    assert np.allclose(R[:, 2], d / np.linalg.norm(d), atol=1e-9)
    assert R[2, 1] <= 1e-6  # image y (down) never points up in the world
    assert np.allclose(mujoco_from_opencv_camera(opencv_from_mujoco_camera(T)), T)
    # MuJoCo's camera looks along its -z: the OpenCV z axis.
    assert np.allclose(-mujoco_from_opencv_camera(T)[:3, 2], R[:, 2])


def _marker_scene(point: np.ndarray, camera: CameraSpec) -> mujoco.MjModel:
    spec = build_spec([], [], camera, PhysicsOptions(), robot=None)
    spec.worldbody.add_geom(
        name="marker",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.01, 0, 0],
        pos=list(point),
        rgba=[1, 0, 0, 1],
    )
    return spec.compile()


def test_rendered_marker_lands_where_K_and_T_world_camera_project_it():
    camera = CameraSpec()
    point = np.array([0.06, -0.09, 0.05])
    model = _marker_scene(point, camera)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom_to_object = np.full(model.ngeom, -1, dtype=np.int32)
    geom_to_object[model.geom("marker").id] = 0
    with RGBDRenderer(model, names.CAMERA, camera.width, camera.height, geom_to_object) as r:
        obs = r.render(data, segmentation=True)
    assert np.allclose(obs.T_world_camera, camera.T_world_camera(), atol=1e-6)
    assert np.allclose(obs.K, camera.K)
    p_cam = apply(invert(obs.T_world_camera), point[None])[0]
    uv = (obs.K @ p_cam)[:2] / p_cam[2]
    vs, us = np.nonzero(obs.segmentation == 0)
    assert len(us) > 50
    assert np.hypot(us.mean() - uv[0], vs.mean() - uv[1]) < 0.5
    # The sphere's nearest visible depth is its centre depth minus about its radius.
    assert obs.depth_m[vs, us].min() == pytest.approx(p_cam[2] - 0.01, abs=1.5e-3)


def test_table_back_projects_flat_at_its_height():
    camera = CameraSpec()
    model = build_spec([], [], camera, PhysicsOptions(), robot=None).compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with RGBDRenderer(model, names.CAMERA, camera.width, camera.height) as r:
        obs = r.render(data)
    points = depth_to_world_points(obs.depth_m, obs.K, obs.T_world_camera)
    on_table = points[(np.abs(points[:, 0]) < 0.3) & (np.abs(points[:, 1]) < 0.3)]
    assert len(on_table) > 50_000
    assert np.abs(on_table[:, 2] - names.TABLE_TOP_Z).max() < 1e-3
    # The background (beyond the far plane) is invalid, never a huge depth.
    assert obs.depth_m.dtype == np.float32 and obs.depth_m.max() < 5.0


def test_known_box_top_back_projects_at_its_true_height(make_box):
    camera = CameraSpec()
    box = make_box((0.05, 0.06, 0.08))
    spec = build_spec(
        [box],
        [(np.array([0.02, 0.03, 0.0401]), np.array([1.0, 0, 0, 0]))],
        camera,
        PhysicsOptions(),
        robot=None,
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=300)
    z_top = data.body(names.object_body(0)).xpos[2] + 0.04
    geom_to_object = np.where(model.geom_bodyid == model.body(names.object_body(0)).id, 0, -1).astype(
        np.int32
    )
    with RGBDRenderer(model, names.CAMERA, camera.width, camera.height, geom_to_object) as r:
        obs = r.render(data, segmentation=True)
    points, pixels = depth_to_points(obs.depth_m, obs.K)
    on_box = obs.segmentation[pixels[:, 0], pixels[:, 1]] == 0
    world = apply(obs.T_world_camera, points[on_box].astype(np.float64))
    centre = data.body(names.object_body(0)).xpos
    inside = (np.abs(world[:, 0] - centre[0]) < 0.022) & (np.abs(world[:, 1] - centre[1]) < 0.027)
    top = world[inside]  # seen from above, the interior of the footprint is the top face
    assert len(top) > 300
    assert np.abs(top[:, 2] - z_top).max() < 1e-3
    assert abs(z_top - 0.08) < 2e-3
