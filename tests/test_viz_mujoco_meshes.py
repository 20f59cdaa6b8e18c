"""Visual meshes and body poses from a MuJoCo model, and the scene snapshot built from them."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
from rerun.chunk import RrdReader

from hggd_sim.render.observation import Observation
from hggd_sim.transforms import make_T
from hggd_sim.viz.mujoco_meshes import body_poses, visual_meshes
from hggd_sim.viz.scene_recording import record_scene

XML = """
<mujoco>
  <asset>
    <material name="blue" rgba="0 0 1 1"/>
    <mesh name="tetra" vertex="0 0 0  0.04 0 0  0 0.04 0  0 0 0.04"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="0.5 0.5 0.1" rgba="0.5 0.5 0.5 1"/>
    <body name="box" pos="0.1 0.2 0.3" euler="0 0 90">
      <freejoint/>
      <geom type="box" size="0.01 0.02 0.03" pos="0.05 0 0" rgba="1 0 0 1"/>
      <geom type="box" size="0.01 0.02 0.03" group="3"/>
    </body>
    <body name="multi" pos="-0.1 0 0.2" euler="30 0 0">
      <geom type="capsule" size="0.01 0.03" rgba="0 1 0 1"/>
      <geom type="sphere" size="0.02" pos="0 0 0.05" material="blue"/>
      <geom type="cylinder" size="0.01 0.02" pos="0 0.05 0" rgba="1 1 1 0"/>
    </body>
    <body name="meshbody" pos="0 -0.2 0.1">
      <geom type="mesh" mesh="tetra" rgba="1 1 0 1"/>
    </body>
    <body name="hidden" pos="0 0 1">
      <geom type="sphere" size="0.01" group="3"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def scene():
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return SimpleNamespace(model=model, data=data)


def test_bodies_with_visual_geoms(scene):
    meshes = visual_meshes(scene.model)
    # collision-only (group 3) and transparent geoms are left out
    assert sorted(meshes) == ["box", "meshbody", "multi", "world"]
    box = meshes["box"]
    assert box.vertices.shape == (8, 3)
    # the box geom sits 5 cm along the body's x axis, half-sizes 1 x 2 x 3 cm
    np.testing.assert_allclose(box.vertices.min(axis=0), [0.04, -0.02, -0.03], atol=1e-12)
    np.testing.assert_allclose(box.vertices.max(axis=0), [0.06, 0.02, 0.03], atol=1e-12)
    np.testing.assert_allclose(box.rgb, np.tile([1, 0, 0, 1], (8, 1)))


def test_merged_geoms_keep_their_colours(scene):
    multi = visual_meshes(scene.model)["multi"]
    colours, counts = np.unique(multi.rgb, axis=0, return_counts=True)
    # green capsule, blue (material) sphere; the transparent cylinder is gone
    assert [tuple(c) for c in colours] == [(0, 0, 1, 1), (0, 1, 0, 1)]
    assert multi.faces.max() == len(multi.vertices) - 1
    sphere = multi.vertices[np.all(multi.rgb == [0, 0, 1, 1], axis=1)]
    np.testing.assert_allclose(np.linalg.norm(sphere - [0, 0, 0.05], axis=1), 0.02, atol=1e-9)
    assert counts.sum() == len(multi.vertices)


def test_body_frame_meshes_land_on_the_geoms(scene):
    """T_world_body @ (body-frame vertices) equals the geom's own world placement."""
    m, d = scene.model, scene.data
    meshes = visual_meshes(m)
    poses = body_poses(m, d, meshes)
    g = next(i for i in range(m.ngeom) if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_MESH)
    adr, n = m.mesh_vertadr[m.geom_dataid[g]], m.mesh_vertnum[m.geom_dataid[g]]
    T_world_geom = make_T(d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g])
    expected = m.mesh_vert[adr : adr + n] @ T_world_geom[:3, :3].T + T_world_geom[:3, 3]
    T = poses["meshbody"]
    got = meshes["meshbody"].vertices @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(got, expected, atol=1e-6)
    # the box body: rotated 90 degrees about z, so its geom offset points along world y
    T = poses["box"]
    np.testing.assert_allclose(T[:3, 3], [0.1, 0.2, 0.3], atol=1e-12)
    centre = meshes["box"].vertices.mean(axis=0) @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(centre, [0.1, 0.25, 0.3], atol=1e-9)
    with pytest.raises(KeyError, match="nobody"):
        body_poses(m, d, ["nobody"])


SCENE_XML = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="0.5 0.5 0.1" rgba="0.5 0.5 0.5 1"/>
    <geom name="table" type="box" size="0.3 0.3 0.01" rgba="0.6 0.4 0.2 1"/>
    <geom name="park_shelf" type="box" size="0.1 0.1 0.01" pos="1 0 0" rgba="1 1 1 1"/>
    <body name="object_00" pos="0.1 0.2 0.3" euler="0 0 90">
      <freejoint/>
      <geom type="box" size="0.01 0.02 0.03" rgba="1 0 0 1" mass="0.2"/>
    </body>
    <body name="object_01" pos="1 0 0.1">
      <freejoint/>
      <geom type="sphere" size="0.02" rgba="0 1 0 1"/>
    </body>
    <body name="ur5e/base" pos="-0.3 0 0">
      <geom type="cylinder" size="0.05 0.05" rgba="0 0 1 1"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_record_scene_uses_the_episode_layout(tmp_path):
    model = mujoco.MjModel.from_xml_string(SCENE_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    objects = [
        SimpleNamespace(name="cracker_box", set_name="ycb"),
        SimpleNamespace(name="pear", set_name="ycb"),
    ]
    scene = SimpleNamespace(model=model, data=data, objects=objects, active=np.array([True, False]))
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.4, 0.9, size=(6, 8)).astype(np.float32)
    depth[:2] = 0.0  # invalid rows
    rgb = rng.integers(0, 256, size=(6, 8, 3), dtype=np.uint8)
    K = np.array([[10.0, 0, 3.5], [0, 10.0, 2.5], [0, 0, 1]])
    obs = Observation(rgb, depth, K, make_T(np.diag([1.0, -1.0, -1.0]), np.array([0, 0, 1.0])))
    path = record_scene(tmp_path / "scene.rrd", scene, obs)
    result = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    chunks = list(RrdReader(path).store().stream())
    assert all(c.is_static for c in chunks if not c.entity_path.startswith("/__"))
    by_entity: dict[str, dict] = {}
    for c in chunks:
        batch = c.to_record_batch()
        by_entity.setdefault(c.entity_path, {}).update(
            {n: batch.column(n).to_pylist()[0] for n in batch.schema.names}
        )
    meshes = {e for e, cols in by_entity.items() if "Mesh3D:vertex_positions" in cols}
    # the table by its geom name, the object by its own name, the robot link by its body name;
    # no floor, no parking shelf, no removed object, no merged world body
    assert meshes == {"/world/scene/table", "/world/objects/cracker_box", "/world/robot/ur5e\\/base"}
    box = by_entity["/world/objects/cracker_box"]
    assert box["name"] == ["cracker_box"] and box["set"] == ["ycb"] and box["body"] == ["object_00"]
    assert box["mass_kg"][0] == pytest.approx(0.2)
    np.testing.assert_allclose(box["Transform3D:translation"], [[0.1, 0.2, 0.3]], atol=1e-7)
    R = np.array(box["Transform3D:mat3x3"][0]).reshape(3, 3).T  # rerun stores column-major
    np.testing.assert_allclose(R, data.xmat[model.body("object_00").id].reshape(3, 3), atol=1e-7)
    table = by_entity["/world/scene/table"]
    np.testing.assert_allclose(table["Transform3D:translation"], [[0.0, 0.0, 0.0]], atol=1e-12)
    positions = np.array(by_entity["/world/cloud"]["Points3D:positions"])
    assert positions.shape == (4 * 8, 3)  # the valid pixels only
    # the camera looks down from z = 1 m: points lie at z = 1 - depth
    np.testing.assert_allclose(np.sort(positions[:, 2]), np.sort(1.0 - depth[2:].ravel()), atol=1e-6)
    packed = np.array(by_entity["/world/cloud"]["Points3D:colors"], dtype=np.uint64)
    red = (packed >> np.uint64(24)) & np.uint64(0xFF)
    np.testing.assert_array_equal(red, rgb[2:, :, 0].ravel())
