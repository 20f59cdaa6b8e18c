"""Every registered detector on one rendered pile; the oracle against the true scene."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from conftest import fresh_cache
from scipy.spatial import cKDTree

from hggd_sim.detectors.base import bind_if_privileged, observation_for, run_detect
from hggd_sim.detectors.cloud import CloudSettings, cropped_world_points
from hggd_sim.detectors.filters import ExecutionLimits, angle_from_vertical
from hggd_sim.detectors.registry import DETECTORS, PolicySpec, available_policies, load_policy, make_detector
from hggd_sim.grasp.gripper_collision import gripper_hull_collisions
from hggd_sim.grasp.hulls import HullSet
from hggd_sim.grasp.mesh_antipodal import antipodal_scores
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.render.observer import Observer
from hggd_sim.scene.generate import build_scene
from hggd_sim.scene.names import TABLE_TOP_Z
from hggd_sim.task import load_task
from hggd_sim.transforms import invert


@pytest.fixture(scope="module")
def pile(tmp_path_factory):
    """A procedural pile (seed 1: capsules, spheres, a blob and a cylinder) and its view."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HGGD_SIM_CACHE", fresh_cache(tmp_path_factory, "cache"))
        task = load_task("pile").with_objects("procedural")
        scene = build_scene(task.scene, seed=1)
        with Observer(scene) as observer:
            obs = observer.observe(segmentation=True)
    return scene, obs


def _surface_world(scene, i: int, n: int = 3000) -> np.ndarray:
    """(n, 3) points on object i's true surface, world frame."""
    mesh = scene.objects[i].mesh.trimesh()
    points, _ = trimesh.sample.sample_surface(mesh, n, seed=np.random.default_rng(i))
    T = scene.object_pose(i)
    return points @ T[:3, :3].T + T[:3, 3]


def _policy(name: str) -> PolicySpec:
    policy = load_policy(name) if name in available_policies() else PolicySpec(name, name)
    if name == "oracle":  # fewer surface samples per object: the first call stays under 1 s
        sampling = replace(policy.settings.sampling, n_surface_points=300)
        policy = replace(policy, settings=replace(policy.settings, sampling=sampling))
    return policy


@pytest.fixture(scope="module")
def detections(pile):
    """Two calls with the same seed and one with another, per registered detector."""
    scene, obs = pile
    out = {}
    for name in sorted(DETECTORS):
        detector = make_detector(_policy(name))
        bind_if_privileged(detector, scene)
        calls = [run_detect(detector, obs, np.random.default_rng(seed), ROBOTIQ_2F85) for seed in (7, 7, 8)]
        out[name] = (detector, calls)
    return out


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_detector_output_is_a_valid_ranked_batch(name, pile, detections):
    scene, obs = pile
    detector, (first, again, other) = detections[name]
    g = first.grasps
    assert detector.name == name
    assert len(g) > 0
    R = g.T_world_grasp[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    np.testing.assert_array_equal(g.T_world_grasp[:, 3], np.broadcast_to([0, 0, 0, 1.0], (len(g), 4)))
    assert np.all(g.width_m > 0) and np.all(g.width_m <= ROBOTIQ_2F85.max_width_m)
    assert np.all(np.diff(g.score) <= 0)
    assert np.isfinite(g.score).all()
    # Deterministic given the seed.
    np.testing.assert_array_equal(g.T_world_grasp, again.grasps.T_world_grasp)
    np.testing.assert_array_equal(g.score, again.grasps.score)
    # Timings per stage, summing to about the call.
    assert first.stage_s and all(v >= 0 for v in first.stage_s.values())
    assert sum(first.stage_s.values()) <= first.detect_s + 1e-3
    # Near what it grasps: the observed surface, or (privileged) the true objects.
    if detector.privileged:
        targets = np.vstack([_surface_world(scene, i) for i in scene.active_indices()])
    else:
        targets = cropped_world_points(obs, CloudSettings(), ExecutionLimits())
    dist, _ = cKDTree(targets).query(g.centers)
    assert dist.max() < 0.045


def test_random_draws_differ_between_seeds(detections):
    _, (first, _, other) = detections["random"]
    assert not np.allclose(first.grasps.centers[:5], other.grasps.centers[:5])


def test_non_privileged_detectors_get_no_segmentation(pile, detections):
    _, obs = pile
    assert obs.segmentation is not None
    for detector, _ in detections.values():
        seen = observation_for(detector, obs)
        assert (seen.segmentation is not None) == detector.privileged
        assert getattr(detector, "scene", None) is None or detector.privileged


def test_oracle_grasps_are_collision_free_on_active_objects(pile, detections):
    scene, _ = pile
    _, (det, _, _) = detections["oracle"]
    g = det.grasps
    active = scene.active_indices()
    assert set(g.object_ids()) <= set(active)
    assert len(set(g.object_ids())) >= 3  # several objects, not one crowded spot
    hulls = HullSet.from_vertices([h for i in active for h in scene.object_hulls_world(i)])
    assert gripper_hull_collisions(
        g.T_world_grasp, g.width_m, hulls, TABLE_TOP_Z, gripper=ROBOTIQ_2F85
    ).collision_free.all()
    opened = gripper_hull_collisions(
        g.T_world_grasp,
        g.width_m,
        hulls,
        TABLE_TOP_Z,
        opening_m=ROBOTIQ_2F85.max_width_m,
        gripper=ROBOTIQ_2F85,
    )
    assert opened.collision_free.all()
    assert np.degrees(angle_from_vertical(g.T_world_grasp)).max() <= 60.0 + 1e-6
    # Each closes antipodally on its own object, at its centre or a little deeper (grasps
    # lifted clear of the table keep their contacts between the pads, ahead of the centre).
    shifts = np.arange(0.0, 0.016, 0.001)
    for T, w, i in zip(g.T_world_grasp, g.width_m, g.object_ids()):
        T_obj = invert(scene.object_pose(i)) @ T
        moved = np.repeat(T_obj[None], len(shifts), axis=0)
        moved[:, :3, 3] += shifts[:, None] * T_obj[:3, 0]
        assert antipodal_scores(scene.objects[i].mesh.trimesh(), moved, w).held.any()


def test_oracle_ignores_inactive_objects(pile, detections):
    scene, obs = pile
    detector, (det, _, _) = detections["oracle"]
    target = int(det.grasps.object_ids()[0])
    scene.active[target] = False
    try:
        without = detector.detect(obs, np.random.default_rng(0))
    finally:
        scene.active[target] = True
    assert target not in set(without.object_ids())
    assert len(without) > 0
