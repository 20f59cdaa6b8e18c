"""Scene generation: determinism, variety, settling, the workspace, and scene.json."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hggd_sim.errors import ConfigError
from hggd_sim.scene import names
from hggd_sim.scene.generate import ObjectPool, build_scene
from hggd_sim.task import load_task


@pytest.fixture(scope="module")
def pile():
    return load_task("pile").with_objects("procedural")


@pytest.fixture(scope="module")
def pool(pile):
    return ObjectPool.from_recipe(pile.scene)


def _poses(scene):
    return np.array([scene.object_pose(i) for i in range(scene.num_objects)])


def test_same_seed_same_scene(pile, pool):
    a = build_scene(pile.scene, 11, pool)
    b = build_scene(pile.scene, 11, ObjectPool.from_recipe(pile.scene))
    assert [o.name for o in a.objects] == [o.name for o in b.objects]
    assert np.array_equal(_poses(a), _poses(b))
    assert np.array_equal(a.active, b.active)


def test_other_seed_other_scene(pile, pool):
    a = build_scene(pile.scene, 1, pool)
    b = build_scene(pile.scene, 2, pool)
    same_objects = [o.name for o in a.objects] == [o.name for o in b.objects]
    assert not same_objects or not np.allclose(_poses(a), _poses(b), atol=1e-3)


@pytest.mark.parametrize("task_name", ["pile", "packed"])
def test_scenes_are_settled_in_the_workspace_with_six_to_eight_objects(task_name):
    task = load_task(task_name).with_objects("procedural")
    pool = ObjectPool.from_recipe(task.scene)
    for seed in (0, 5):
        scene = build_scene(task.scene, seed, pool)
        active = scene.active_indices()
        assert 6 <= len(active) <= 8
        for i in active:
            assert scene.in_workspace(i)
            v = scene.object_velocity(i)
            assert np.abs(v[:3]).sum() < task.scene.settle.lin_vel_tol
            # Resting on the table or on another object, never sunk below the table.
            lowest = (scene.object_hulls_world(i)[0][:, 2]).min()
            assert lowest > names.TABLE_TOP_Z - 0.003
        for i in set(range(scene.num_objects)) - set(active):
            assert scene.object_pose(i)[1, 3] > 2.0  # parked far away


def test_pile_box_is_removed(pile, pool):
    scene = build_scene(pile.scene, 3, pool)
    g = scene.model.geom(f"{names.PILE_BOX_PREFIX}px").id
    assert scene.model.geom_contype[g] == 0 and scene.model.geom_rgba[g, 3] == 0


def test_packed_objects_start_upright(pool):
    task = load_task("packed").with_objects("ycb-test")
    scene = build_scene(task.scene, 0, ObjectPool.from_recipe(task.scene))
    tilts = [np.degrees(np.arccos(scene.object_pose(i)[2, 2])) for i in scene.active_indices()]
    assert np.median(tilts) < 20


def test_scene_json_records_names_sets_meshes_and_poses(pile, pool):
    scene = build_scene(pile.scene, 4, pool)
    record = scene.to_json()
    assert record["seed"] == 4 and record["layout"] == "pile"
    assert len(record["objects"]) == scene.num_objects
    for i, obj in enumerate(record["objects"]):
        assert obj["name"] == scene.objects[i].name and obj["set"] == "procedural"
        assert len(obj["mesh_hash"]) == 64
        assert np.allclose(obj["T_world_object"], scene.object_pose(i))
        assert obj["mass_kg"] == pytest.approx(scene.objects[i].mass_kg, rel=1e-6)


def test_removing_an_object_parks_it_without_disturbing_the_rest(pile, pool):
    import mujoco

    scene = build_scene(pile.scene, 6, pool)
    before = _poses(scene)
    scene.remove_object(0)
    mujoco.mj_step(scene.model, scene.data, nstep=250)
    after = _poses(scene)
    assert not scene.active[0]
    assert scene.object_pose(0)[1, 3] > 2.0 and abs(scene.object_velocity(0)).max() < 1e-2
    # Objects resting on the removed one may move; the others stay within a few mm.
    moved = np.linalg.norm(after[1:, :3, 3] - before[1:, :3, 3], axis=1)
    assert np.median(moved) < 0.005


def test_bad_task_fields_are_named(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[scene]\nlayout = "heap"\n')
    with pytest.raises(ConfigError) as err:
        load_task(bad)
    assert err.value.field == "scene.layout" and str(bad) in str(err.value)
    bad.write_text("[scene]\nnum_objects = [9, 3]\n")
    with pytest.raises(ConfigError, match="num_objects"):
        load_task(bad)
    bad.write_text("[scene.camera]\nfocal = 400\n")
    with pytest.raises(ConfigError) as err:
        load_task(bad)
    assert err.value.field == "scene.camera.focal" and "focal_px" in str(err.value)
    with pytest.raises(ConfigError, match="available: packed, pile"):
        load_task("heap")
    assert dataclasses.replace(load_task("pile")).name == "pile"
