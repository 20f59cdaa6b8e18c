"""The antipodal (GPD-style) detector on a single box, seen only through the depth image.

The ranking, the approach cone and the collision checks are the policy's pipeline stages, so
the tests of what the robot is handed go through the policy's detector (``make_detector``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from conftest import fresh_cache

from hggd_sim.detectors.antipodal import AntipodalDetector, AntipodalSettings
from hggd_sim.detectors.base import DetectorError, run_detect
from hggd_sim.detectors.filters import ExecutionLimits, angle_from_vertical
from hggd_sim.detectors.registry import load_policy, make_detector
from hggd_sim.grasp.gripper_collision import gripper_hull_collisions
from hggd_sim.grasp.hulls import HullSet
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.postprocess.region import ExecutionRegion, RegionSettings
from hggd_sim.render.observer import Observer
from hggd_sim.scene.generate import build_scene
from hggd_sim.scene.names import TABLE_TOP_Z
from hggd_sim.task import load_task

EXTENTS = np.array([0.05, 0.07, 0.10])  # standing on its 5 x 7 cm face when packed


@pytest.fixture(scope="module")
def box_scene(tmp_path_factory):
    meshes = tmp_path_factory.mktemp("meshes")
    trimesh.creation.box(EXTENTS).export(meshes / "box.stl")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HGGD_SIM_CACHE", fresh_cache(tmp_path_factory, "cache"))
        task = load_task("packed").with_objects(f"mesh-dir:{meshes}")
        scene = build_scene(replace(task.scene, num_objects=(1, 1)), seed=0)
        with Observer(scene) as observer:
            obs = observer.observe()
    return scene, obs


def _box_axes(scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The box's face normals (columns), its centre and its extents along those normals."""
    T = scene.object_pose(0)
    mesh_extents = scene.objects[0].mesh.extents_m
    return T[:3, :3], T[:3, 3], mesh_extents


def _policy_grasps(obs, rng, max_approach_deg: float | None = None):
    """The ``antipodal`` policy's grasps (detector and pipeline), with its execution region's
    cone narrowed to ``max_approach_deg`` where given."""
    policy = load_policy("antipodal")
    if max_approach_deg is not None:
        narrow = ExecutionRegion(RegionSettings(max_approach_deg=max_approach_deg))
        stages = tuple(narrow if s.name == narrow.name else s for s in policy.pipeline.stages)
        assert narrow in stages
        policy = replace(policy, pipeline=replace(policy.pipeline, stages=stages))
    return run_detect(make_detector(policy), obs, rng, ROBOTIQ_2F85).grasps


def test_best_grasp_closes_across_two_box_faces(box_scene):
    scene, obs = box_scene
    R, center, extents = _box_axes(scene)
    assert R[2, np.argmax(extents)] == pytest.approx(1.0, abs=1e-3)  # it stands upright
    g = _policy_grasps(obs, np.random.default_rng(0))
    assert len(g) > 0
    y = g.closing[0]
    cos = np.abs(R.T @ y)  # |cos| to each face normal
    face = int(np.argmax(cos))
    assert cos[face] >= np.cos(np.radians(15.0))
    assert face != int(np.argmax(extents))  # across a horizontal side, not the 10 cm height
    # Inside the box, midway between the two faces it closes on, opening about their distance.
    local = R.T @ (g.centers[0] - center)
    assert np.all(np.abs(local) <= 0.5 * extents)
    assert abs(local[face]) <= 0.01
    assert extents[face] <= g.width_m[0] <= min(extents[face] + 0.02, ROBOTIQ_2F85.max_width_m)
    assert np.degrees(angle_from_vertical(g.T_world_grasp[:1]))[0] <= 30.0


def test_box_grasps_are_collision_free_against_the_true_box(box_scene):
    scene, obs = box_scene
    g = _policy_grasps(obs, np.random.default_rng(1))
    assert len(g) >= 5
    hulls = HullSet.from_vertices(scene.object_hulls_world(0))
    free = gripper_hull_collisions(
        g.T_world_grasp,
        g.width_m,
        hulls,
        TABLE_TOP_Z,
        opening_m=ROBOTIQ_2F85.max_width_m,
        gripper=ROBOTIQ_2F85,
    )
    assert free.collision_free[:5].all()
    assert free.collision_free.mean() >= 0.8


def test_a_narrower_cone_keeps_to_it(box_scene):
    _, obs = box_scene
    g = _policy_grasps(obs, np.random.default_rng(0), max_approach_deg=20.0)
    assert len(g) > 0
    assert np.degrees(angle_from_vertical(g.T_world_grasp)).max() <= 20.0 + 1e-6


def test_an_empty_table_gives_no_grasp(box_scene):
    _, obs = box_scene
    far_away = ExecutionLimits(workspace_xy_m=((0.55, 0.55), (0.65, 0.55), (0.65, 0.65), (0.55, 0.65)))
    detector = AntipodalDetector(AntipodalSettings(limits=far_away))
    with pytest.raises(DetectorError, match="bind_gripper"):
        detector.detect(obs, np.random.default_rng(0))
    detector.bind_gripper(ROBOTIQ_2F85)
    g = detector.detect(obs, np.random.default_rng(0))
    assert len(g) == 0
    assert set(detector.last_timings) >= {"cloud", "candidates"}
