"""Dataset writer: split rules, view sampling, files on disk, resume, and eval-offline."""

from __future__ import annotations

import json
from dataclasses import asdict, replace

import numpy as np
import pytest

from hggd_sim.errors import ConfigError
from hggd_sim.grasp.mesh_antipodal import AntipodalConfig
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.labels import dataset as ds
from hggd_sim.labels.scene_labels import SceneLabelConfig
from hggd_sim.labels.view_labels import read_view_labels
from hggd_sim.labels.views import ViewSampler
from hggd_sim.objects import ycb
from hggd_sim.objects.decompose import DecompositionParams
from hggd_sim.scene.io import read_camera

FAST = SceneLabelConfig(sampling=AntipodalConfig(n_surface_points=60, n_approach=4))


def test_train_split_refuses_test_objects():
    for objects in ("ycb-test", "ycb", "procedural,ycb-test"):
        with pytest.raises(ConfigError, match="field 'objects'.*ycb-test objects.*use ycb-train"):
            ds.DatasetSpec(objects=objects).validate()
    with pytest.raises(ConfigError, match="test split uses only"):
        ds.DatasetSpec(objects="ycb-train", split="test").validate()
    ds.DatasetSpec(objects="ycb-train,procedural").validate()
    ds.DatasetSpec(objects="ycb-test", split="test").validate()


def test_train_split_refuses_val_objects_and_val_split_takes_only_them():
    for objects in ("ycb-val", "ycb", "ycb-train,ycb-val"):
        with pytest.raises(ConfigError, match="field 'objects'.*6 ycb-val objects.*use ycb-train"):
            ds.DatasetSpec(objects=objects).validate()
    for objects in ("ycb-train", "ycb", "procedural", "ycb-test", "ycb-val,procedural"):
        with pytest.raises(ConfigError, match="field 'objects'.*a val split uses only 'ycb-val'"):
            ds.DatasetSpec(objects=objects, split="val").validate()
    with pytest.raises(ConfigError, match="field 'split'.*train, val, test"):
        ds.DatasetSpec(split="dev").validate()
    spec = ds.DatasetSpec(objects="ycb-val", split="val")
    spec.validate()
    assert {ds.scene_split(spec, k) for k in range(30)} == {"val"}


def test_dataset_cli_split_val_takes_the_val_objects(tmp_path, monkeypatch, capsys):
    from hggd_sim.cli import main

    seen = []

    def fake(spec, out, workers, progress):
        spec.validate()
        seen.append(spec)
        return ds.DatasetReport(0, 0, 0.0, 0)

    monkeypatch.setattr(ds, "generate_dataset", fake)
    assert main(["dataset", "--out", str(tmp_path / "d"), "--split", "val"]) == 0
    assert (seen[0].split, seen[0].objects) == ("val", "ycb-val")
    assert main(["dataset", "--out", str(tmp_path / "d"), "--split", "val", "--objects", "ycb-train"]) == 2
    assert "field 'objects': a val split uses only 'ycb-val'" in capsys.readouterr().err


def test_a_dataset_whose_set_changed_members_does_not_resume(tmp_path):
    spec = ds.DatasetSpec(objects="ycb-train,procedural")
    card = {"spec": json.loads(json.dumps(spec.to_json())), "objects": ["044_flat_screwdriver"]}
    (tmp_path / "dataset.json").write_text(json.dumps(card))
    with pytest.raises(ConfigError, match="dataset.json.*'objects'.*held 1 objects .* holds 70 now"):
        ds.generate_dataset(spec, tmp_path, progress=False)
    assert not (tmp_path / "scenes").exists()


def test_dataset_cli_sets_the_label_density(tmp_path, monkeypatch):
    from hggd_sim.cli import main

    seen = []

    def fake(spec, out, workers, progress):
        spec.validate()
        seen.append(spec.labels.sampling)
        return ds.DatasetReport(0, 0, 0.0, 0)

    monkeypatch.setattr(ds, "generate_dataset", fake)
    args = ["dataset", "--out", str(tmp_path / "d"), "--label-points", "4000", "--label-approaches", "24"]
    assert main(args) == 0
    assert (seen[0].n_surface_points, seen[0].n_approach) == (4000, 24)
    assert seen[0].friction_mu == AntipodalConfig().friction_mu  # the rest keeps its defaults
    bad = SceneLabelConfig(sampling=AntipodalConfig(n_approach=0))
    with pytest.raises(ConfigError, match="labels.sampling.n_approach"):
        ds.DatasetSpec(labels=bad).validate()


def test_splits_every_tenth_scene_is_val():
    spec = ds.DatasetSpec(scenes=30)
    assert [k for k in range(30) if ds.scene_split(spec, k) == "val"] == [9, 19, 29]
    assert ds.scene_split(ds.DatasetSpec(objects="ycb-test", split="test"), 9) == "test"


def test_views_lie_on_the_cap_and_look_at_the_workspace():
    sampler = ViewSampler()
    rng = np.random.default_rng(0)
    for _ in range(200):
        T = sampler.sample(rng)
        eye, z = T[:3, 3], T[:3, 2]
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
        # The optical axis passes within the jitter of the workspace centre on the table.
        hit = eye + z * (-eye[2] / z[2])
        assert np.all(np.abs(hit[:2]) <= sampler.target_jitter_m + 1e-9) and abs(hit[2]) < 1e-9
        d = np.linalg.norm(eye - hit)
        assert 0.5 - 1e-9 <= d <= 0.8 + 1e-9
        assert 35 - 1e-6 <= np.degrees(np.arcsin((eye[2] - hit[2]) / d)) <= 75 + 1e-6
        assert abs(np.degrees(np.arctan2(eye[1] - hit[1], eye[0] - hit[0]))) <= 60 + 1e-6


def test_dataset_files_resume_and_eval_offline(tmp_path, monkeypatch, capsys):
    out = tmp_path / "data"
    spec = ds.DatasetSpec(objects="procedural", scenes=2, views=2, seed=3, labels=FAST)
    report = ds.generate_dataset(spec, out, progress=False)
    assert (report.generated, report.skipped) == (2, 0)
    card = json.loads((out / "dataset.json").read_text())
    assert card["views"] == 4 and card["splits"]["train"]["scenes"] == 2
    assert card["scene_seeds"]["00001"] == ds.scene_seed(3, 1)
    for k in range(2):
        scene_dir = out / "scenes" / ds.scene_id(k)
        meta = json.loads((scene_dir / "scene.json").read_text())
        assert meta["task"] == ("pile", "packed")[k] and meta["layout"] == meta["task"]
        assert meta["decomposition"] == asdict(DecompositionParams())
        poses = []
        for j in range(2):
            view = scene_dir / f"view_{j:02d}"
            assert {p.name for p in view.iterdir()} == {"rgb.png", "depth.npy", "camera.json", "labels.npz"}
            K, T, w, h = read_camera(view / "camera.json")
            depth = np.load(view / "depth.npy")
            assert depth.shape == (h, w) and depth.dtype == np.float32 and (depth > 0).mean() > 0.9
            labels = read_view_labels(view / "labels.npz").decode(K, T, depth)
            assert len(labels) == meta["view_labels"][j] > 0
            # Every decoded label points away from this camera and sits on a labelled object.
            assert np.all(np.einsum("ij,ij->i", labels.approach, labels.centers - T[:3, 3]) > 0)
            assert set(labels.object_id) <= set(range(len(meta["objects"])))
            poses.append(T)
        assert not np.allclose(poses[0], poses[1])  # views differ
    # Resume: finished scenes are skipped, an unfinished one (no marker) is redone.
    (out / "scenes" / "00001" / ds.DONE).unlink()
    calls = []
    real = ds.generate_scene
    monkeypatch.setattr(ds, "generate_scene", lambda s, k, o: calls.append(k) or real(s, k, o))
    report = ds.generate_dataset(spec, out, progress=False)
    assert calls == [1] and (report.generated, report.skipped) == (1, 1)
    # Another spec is refused before anything is written; the stored scenes stay as they were.
    with pytest.raises(ConfigError, match="dataset.json.*'seed'.*stored 3, requested 4"):
        ds.generate_dataset(replace(spec, seed=4), out, progress=False)
    denser = SceneLabelConfig(sampling=AntipodalConfig(n_surface_points=61, n_approach=4))
    denser = replace(spec, labels=denser)
    with pytest.raises(ConfigError, match="labels.sampling.n_surface_points.*stored 60, requested 61"):
        ds.generate_dataset(denser, out, progress=False)
    assert calls == [1]

    from hggd_sim.cli import main

    assert main(["eval-offline", "--data", str(out), "--split", "train", "--policy", "random", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert {"cr", "cfr", "as"} <= set(result) and result["views"] == 4
    assert 0.0 <= result["cfr"] <= 1.0 and 0.0 <= result["as"] <= 1.0
    # Scenes labelled against another gripper model are refused too (the card says nothing of it).
    meta_path = out / "scenes" / "00000" / "scene.json"
    meta = json.loads(meta_path.read_text())
    assert meta["gripper"] == ROBOTIQ_2F85.digest
    meta.pop("gripper")
    meta_path.write_text(json.dumps(meta))
    (out / "scenes" / "00001" / ds.DONE).unlink()
    with pytest.raises(ConfigError, match="00000/scene.json.*gripper.*one follower box"):
        ds.generate_dataset(spec, out, progress=False)
    assert calls == [1]
    # eval-offline still judges such a split, and says which gripper its labels were made with.
    assert result["labels_gripper"] == result["gripper"] == ROBOTIQ_2F85.digest
    assert main(["eval-offline", "--data", str(out), "--split", "train", "--policy", "random"]) == 0
    assert f"labels were made with gripper model {ds.UNRECORDED_GRIPPER}" in capsys.readouterr().out


def test_a_scene_that_cannot_be_built_is_recorded_and_the_run_goes_on(tmp_path, monkeypatch):
    """A seed whose every candidate is rejected (SceneError) is marked failed, kept out of
    the card's counts and of every split, and not redone on resume; other errors still stop
    the run."""
    from hggd_sim.detectors.hggd.data import split_views
    from hggd_sim.errors import SceneError
    from hggd_sim.scene import generate

    real = generate.build_scene
    bad_seed = ds.scene_seed(3, 0)

    def build(recipe, seed, *args, **kwargs):
        if seed == bad_seed:
            raise SceneError(f"no valid pile scene for seed {seed} in 10 candidates")
        return real(recipe, seed, *args, **kwargs)

    monkeypatch.setattr(generate, "build_scene", build)
    out = tmp_path / "data"
    spec = ds.DatasetSpec(objects="procedural", scenes=2, views=1, seed=3, labels=FAST)
    report = ds.generate_dataset(spec, out, progress=False)
    assert (report.generated, report.failed) == (2, 1)
    card = json.loads((out / "dataset.json").read_text())
    assert list(card["failed_scenes"]) == ["00000"] and str(bad_seed) in card["failed_scenes"]["00000"]
    assert card["scenes"] == 1 and card["splits"]["train"]["scenes"] == 1
    assert [d.name for d in ds.scene_dirs(out)] == ["00001"]
    assert [p.parent.name for p in split_views(out, "train")] == ["00001"]
    again = ds.generate_dataset(spec, out, progress=False)
    assert (again.generated, again.skipped, again.failed) == (0, 2, 1)

    def broken(recipe, seed, *args, **kwargs):
        raise ConfigError("tasks/pile.toml", "objects", "unknown set")

    monkeypatch.setattr(generate, "build_scene", broken)
    with pytest.raises(ConfigError):
        one = ds.DatasetSpec(objects="procedural", scenes=1, seed=4)
        ds.generate_dataset(one, tmp_path / "x", progress=False)


def test_a_scene_is_rebuilt_with_the_hulls_it_was_labelled_on(tmp_path, monkeypatch):
    from hggd_sim.labels import evaluate
    from hggd_sim.scene import generate

    scene_dir = tmp_path / "00000"
    scene_dir.mkdir()
    meta = {"objects_spec": "procedural", "index": 0, "scene_seed": 5, "objects": []}
    (scene_dir / "scene.json").write_text(json.dumps(meta))
    built = []

    def capture(recipe, seed, *args, **kwargs):
        built.append((recipe.decomposition, seed))
        raise RuntimeError("captured")

    monkeypatch.setattr(generate, "build_scene", capture)
    with pytest.raises(RuntimeError, match="captured"):
        evaluate.restore_scene(scene_dir)
    # Written before scene.json recorded the hulls: the defaults of then.
    assert built[-1] == (ds.UNRECORDED_DECOMPOSITION, 5)
    assert ds.UNRECORDED_DECOMPOSITION != DecompositionParams()

    recorded = DecompositionParams(threshold=0.06, max_convex_hull=8)
    (scene_dir / "scene.json").write_text(json.dumps(meta | {"decomposition": asdict(recorded)}))
    with pytest.raises(RuntimeError, match="captured"):
        evaluate.restore_scene(scene_dir)
    assert built[-1] == (recorded, 5)

    bad = meta | {"decomposition": asdict(recorded) | {"preprocess_mode": "sometimes"}}
    (scene_dir / "scene.json").write_text(json.dumps(bad))
    with pytest.raises(ConfigError, match="scene.json.*decomposition.preprocess_mode"):
        evaluate.restore_scene(scene_dir)


def test_a_val_dataset_marks_every_scene_val_and_eval_offline_takes_it(tmp_path, capsys):
    from hggd_sim.cli import main

    out = tmp_path / "val"
    spec = ds.DatasetSpec(objects="ycb-val", scenes=2, views=1, seed=5, split="val", labels=FAST)
    ds.generate_dataset(spec, out, progress=False)
    card = json.loads((out / "dataset.json").read_text())
    assert set(card["splits"]) == {"val"} and card["objects"] == ycb.val_names()
    assert [d.name for d in ds.scene_dirs(out, "val")] == ["00000", "00001"]
    for d in ds.scene_dirs(out):
        meta = json.loads((d / "scene.json").read_text())
        assert meta["split"] == "val" and {o["name"] for o in meta["objects"]} <= set(card["objects"])
    assert main(["eval-offline", "--data", str(out), "--split", "val", "--policy", "random", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["split"] == "val" and result["views"] == 2
