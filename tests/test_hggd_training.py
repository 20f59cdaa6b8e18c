"""HGGD on a rendered scene: training views, a few training steps, train/resume, inference, the policy."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import fresh_cache

torch = pytest.importorskip("torch")

from scipy.spatial import cKDTree  # noqa: E402

from hggd_sim.detectors.base import validate_grasps  # noqa: E402
from hggd_sim.detectors.hggd import train as tr  # noqa: E402
from hggd_sim.detectors.hggd.data import ViewDataset, load_view, nested_subset, split_views  # noqa: E402
from hggd_sim.detectors.hggd.model import HGGD, load_checkpoint, predict, save_checkpoint  # noqa: E402
from hggd_sim.detectors.hggd.model_config import InferenceConfig, ModelConfig  # noqa: E402
from hggd_sim.errors import ConfigError, HggdSimError  # noqa: E402
from hggd_sim.grasp.codec import project  # noqa: E402
from hggd_sim.grasp.mesh_antipodal import AntipodalConfig  # noqa: E402
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85  # noqa: E402
from hggd_sim.labels import dataset as ds  # noqa: E402
from hggd_sim.labels.evaluate import read_observation  # noqa: E402
from hggd_sim.labels.scene_labels import SceneLabelConfig  # noqa: E402
from hggd_sim.render.pointcloud import depth_to_points  # noqa: E402

FAST = SceneLabelConfig(sampling=AntipodalConfig(n_surface_points=60, n_approach=4))
MC = ModelConfig()
W_HI = 50.0 * np.e
STEP = tr.TrainConfig(batch_size=1, k_center_train=4, gt_centres=4)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    """A one-scene, one-view dataset (seed 3: its view holds 21 labels)."""
    out = tmp_path_factory.mktemp("hggd-data")
    with pytest.MonkeyPatch.context() as mp:  # the autouse cache fixture is per test
        mp.setenv("HGGD_SIM_CACHE", fresh_cache(tmp_path_factory, "hggd-cache"))
        spec = ds.DatasetSpec(objects="procedural", scenes=1, views=1, seed=3, labels=FAST)
        ds.generate_dataset(spec, out, progress=False)
    return out


@pytest.fixture(scope="module")
def view_dir(data_dir):
    (view,) = split_views(data_dir, "train")
    return view


@pytest.fixture(scope="module")
def view(view_dir):
    v = load_view(view_dir, MC)
    assert len(v.labels) >= 10
    return v


def test_train_view_targets_match_the_labels(view, data_dir):
    t = view.labels.tuples
    assert view.input.shape == (4, 360, 640) and view.heatmap.shape == (360, 640)
    assert view.heatmap[np.rint(t.v).astype(int), np.rint(t.u).astype(int)].min() == pytest.approx(1.0)
    assert 0 < view.grid.mask.sum() <= len(t)
    # The labels in the camera frame project back to their pixels, centre depth = surface + d.
    c = view.label_T_camera[:, :3, 3]
    u, v = project(c, view.K)
    np.testing.assert_allclose(np.stack([u, v], 1), np.stack([t.u, t.v], 1), atol=1e-6)
    surface = view.depth_m[np.rint(t.v).astype(int), np.rint(t.u).astype(int)]
    np.testing.assert_allclose(c[:, 2] - surface, t.depth_offset_m, atol=1e-5)
    R = view.label_T_camera[:, :3, :3]
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    assert len(ViewDataset(data_dir, "train", MC)) == 1
    joined = ViewDataset([data_dir, data_dir], "train", MC)  # folders are joined in order
    assert joined.views == [view.path, view.path]
    with pytest.raises(HggdSimError, match="no dataset folder"):
        ViewDataset([], "train", MC)
    with pytest.raises(HggdSimError, match="no finished views"):
        ViewDataset(data_dir, "val", MC)
    with pytest.raises(HggdSimError, match="not a dataset folder"):
        split_views(data_dir / "scenes", "train")


def test_a_few_training_steps_lower_the_loss(view):
    torch.manual_seed(0)
    model = HGGD(MC)
    model.train()
    optimiser = torch.optim.AdamW(model.parameters(), lr=2e-3, weight_decay=1e-2)
    totals = []
    for step in range(8):
        loss, result = tr.training_step(model, [view], STEP, np.random.default_rng([0, step]), False)
        assert torch.isfinite(loss)
        assert result.regions > 0
        assert set(result.losses) == {"heatmap", "theta_cls", "regression", "anchor", "offset", "total"}
        assert result.losses["total"] == pytest.approx(
            sum(tr.WEIGHTS[k] * result.losses[k] for k in tr.WEIGHTS), rel=1e-5
        )
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_value_(model.parameters(), 1.0)
        optimiser.step()
        totals.append(result.losses["total"])
    assert totals[-1] < 0.7 * totals[0], totals


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_train_killed_and_resumed_continues_the_same_run(data_dir, tmp_path):
    config = tr.TrainConfig(
        epochs=4,
        batch_size=1,
        k_center_train=2,
        gt_centres=2,
        checkpoint_every=1,
        max_steps=4,
        warmup_steps=1,
    )
    straight = tmp_path / "straight"
    assert tr.train(data_dir, straight, config, MC, progress=False) == straight / "model.pt"
    want = _rows(straight / "losses.csv")
    assert [int(r["step"]) for r in want] == [0, 1, 2, 3]

    out = tmp_path / "run"
    real, calls = tr.training_step, []

    def dies_at_step_2(*args, **kwargs):
        if len(calls) == 2:
            raise RuntimeError("killed")
        calls.append(1)
        return real(*args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tr, "training_step", dies_at_step_2)
        with pytest.raises(RuntimeError, match="killed"):
            tr.train(data_dir, out, config, MC, progress=False)
    assert [int(r["step"]) for r in _rows(out / "losses.csv")] == [0, 1]
    assert load_checkpoint(out / "last.pt")[1]["step"] == 2 and not (out / "model.pt").exists()
    with pytest.raises(HggdSimError, match="--resume"):
        tr.train(data_dir, out, config, MC, progress=False)
    # A run killed after logging a step but before its checkpoint: resuming drops that row.
    with open(out / "losses.csv", "a", newline="") as f:
        f.write("2,0,0.1,99.0,,,,,,0,0.0\n")
    tr.train(data_dir, out, config, MC, resume=True, progress=False)
    rows = _rows(out / "losses.csv")
    assert [int(r["step"]) for r in rows] == [0, 1, 2, 3]
    # Weights, optimiser, schedule, data order and randomness all continue as if never killed.
    for a, b in zip(rows, want):
        assert float(a["total"]) == pytest.approx(float(b["total"]), rel=1e-6)
        assert float(a["lr"]) == pytest.approx(float(b["lr"]), rel=1e-9)
    model, payload = load_checkpoint(out / "model.pt")
    assert payload["step"] == 4 and isinstance(model, HGGD) and not model.training
    reference, _ = load_checkpoint(straight / "model.pt")
    for (k, a), b in zip(model.state_dict().items(), reference.state_dict().values()):
        torch.testing.assert_close(a, b, msg=k)
    card = json.loads((out / "train.json").read_text())
    assert card["steps"] == 4 and card["train_views"] == 1
    assert card["data"] == [str(data_dir.resolve())]


def test_train_view_subsets_are_seeded_and_nested():
    small, large = nested_subset(5000, 2000, seed=7), nested_subset(5000, 5000 - 1, seed=7)
    assert len(small) == 2000 and len(np.unique(small)) == 2000 and np.all(np.diff(small) > 0)
    assert set(small) <= set(large) and set(nested_subset(5000, 500, seed=7)) <= set(small)
    np.testing.assert_array_equal(small, nested_subset(5000, 2000, seed=7))
    assert not np.array_equal(small, nested_subset(5000, 2000, seed=8))
    assert small.min() >= 0 and small.max() < 5000 and small.max() > 4500  # drawn from all of them
    np.testing.assert_array_equal(nested_subset(4, 4, seed=0), [0, 1, 2, 3])
    with pytest.raises(HggdSimError):
        nested_subset(4, 5, seed=0)


def test_training_on_a_subset_of_the_train_views(data_dir, tmp_path):
    config = tr.TrainConfig(batch_size=1, k_center_train=2, gt_centres=2, max_steps=1, max_train_views=2)
    three = [data_dir] * 3
    tr.train(three, tmp_path / "run", config, MC, progress=False)
    card = json.loads((tmp_path / "run" / "train.json").read_text())
    assert (card["train_views"], card["train_views_available"], card["train"]["max_train_views"]) == (2, 3, 2)
    assert card["stopped"] == "max_steps"
    subset = ViewDataset(three, "train", MC).subset(nested_subset(3, 2, seed=0))
    assert len(subset) == 2 and subset.folders == [data_dir] * 3
    with pytest.raises(HggdSimError, match="max_train_views 4: .* hold 3 train views"):
        tr.train(three, tmp_path / "bad", replace(config, max_train_views=4), MC, progress=False)


def test_training_on_a_frozen_ghm_changes_only_nmg(data_dir, tmp_path):
    torch.manual_seed(3)
    source = save_checkpoint(tmp_path / "source.pt", HGGD(MC))
    config = tr.TrainConfig(
        epochs=3,
        batch_size=1,
        k_center_train=2,
        gt_centres=4,
        max_steps=3,
        warmup_steps=1,
        ghm_from=str(source),
    )
    variant = ModelConfig(fusion=False)  # an NMG ablation on the source's GHM
    tr.train(data_dir, tmp_path / "run", config, variant, progress=False)
    trained, _ = load_checkpoint(tmp_path / "run" / "model.pt")
    original, _ = load_checkpoint(source)
    assert trained.config == variant
    for (k, a), b in zip(trained.ghm.state_dict().items(), original.ghm.state_dict().values()):
        torch.testing.assert_close(a, b, msg=k)  # weights and batch-norm statistics
    moved = [not torch.equal(a, b) for a, b in zip(trained.nmg.parameters(), HGGD(variant).nmg.parameters())]
    assert any(moved)
    rows = _rows(tmp_path / "run" / "losses.csv")
    # The GHM losses are logged but not optimised: the total is the NMG part alone.
    for r in rows:
        nmg = tr.WEIGHTS["anchor"] * float(r["anchor"]) + tr.WEIGHTS["offset"] * float(r["offset"])
        assert float(r["total"]) == pytest.approx(nmg, rel=1e-5) and float(r["heatmap"]) > 0
    card = json.loads((tmp_path / "run" / "train.json").read_text())
    assert card["trained_parameters"] == sum(p.numel() for p in trained.nmg.parameters())
    with pytest.raises(HggdSimError, match="model config differs"):
        other = tr.TrainConfig(batch_size=1, max_steps=1, ghm_from=str(source))
        tr.train(data_dir, tmp_path / "bad", other, ModelConfig(feature_dim=16), progress=False)


def test_training_from_a_checkpoint_starts_at_its_weights_and_anchors(data_dir, tmp_path):
    torch.manual_seed(4)
    model = HGGD(MC)
    model.nmg.anchors.gamma.mul_(0.5)  # anchors a fresh model does not have
    source = save_checkpoint(tmp_path / "source.pt", model)
    config = tr.TrainConfig(
        batch_size=1,
        k_center_train=2,
        gt_centres=4,
        max_steps=1,
        warmup_steps=1,
        lr=1e-9,
        shift_epochs=0,
        init_from=str(source),
    )
    tr.train(data_dir, tmp_path / "run", config, MC, progress=False)
    trained, _ = load_checkpoint(tmp_path / "run" / "model.pt")
    torch.testing.assert_close(trained.nmg.anchors.gamma, model.nmg.anchors.gamma)
    # One step at lr 1e-9 leaves every weight where the source had it (and far from a new init).
    for (k, a), b in zip(trained.state_dict().items(), model.state_dict().values()):
        if a.is_floating_point() and "running" not in k:
            torch.testing.assert_close(a, b, atol=1e-6, rtol=0, msg=k)
    fresh = tmp_path / "fresh"
    tr.train(data_dir, fresh, replace(config, init_from=""), MC, progress=False)
    scratch, _ = load_checkpoint(fresh / "model.pt")
    assert not torch.equal(scratch.nmg.anchors.gamma, model.nmg.anchors.gamma)
    with pytest.raises(HggdSimError, match="model config differs"):
        tr.train(data_dir, tmp_path / "bad", config, ModelConfig(feature_dim=16), progress=False)
    with pytest.raises(ConfigError, match="not both"):
        replace(config, ghm_from=str(source)).validate()
    with pytest.raises(ConfigError) as err:
        replace(config, shift_epochs=-1).validate()
    assert err.value.field == "shift_epochs"


def test_predict_on_a_rendered_scene(view_dir):
    obs = read_observation(view_dir)
    torch.manual_seed(0)
    model = HGGD(MC).eval()
    config = InferenceConfig(heat_threshold=0.0)
    found, timings = predict(model, obs.rgb, obs.depth_m, obs.K, config, np.random.default_rng(0))
    assert {"preprocess", "ghm", "regions", "nmg", "decode"} <= set(timings)
    assert all(t >= 0 for t in timings.values())
    n = len(found.score)
    assert 0 < n <= config.k_center * config.top_anchors
    T = found.T_camera_grasp
    R = T[:, :3, :3]
    assert np.isfinite(T).all()
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), (n, 3, 3)), atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    np.testing.assert_allclose(T[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (n, 4)))
    assert np.all(np.diff(found.score) <= 0) and np.all((found.score > 0) & (found.score < 1))
    # Every grasp approaches away from the camera (|gamma| < 60 degrees, |beta| < 90 degrees).
    c = T[:, :3, 3]
    assert np.all(np.einsum("ni,ni->n", R[:, :, 0], c / np.linalg.norm(c, axis=1, keepdims=True)) > 0)
    # Widths: 50 px e^[-1, 1] at the centre's depth, before the policy clips them to 85 mm.
    fx = obs.K[0, 0]
    z_max = obs.depth_m.max() + 0.02
    assert np.all(found.width_m > 0) and np.all(found.width_m <= W_HI * z_max / fx + 1e-9)
    # Centres lie near the observed surface: at most 2 cm (depth shift) along the ray and
    # 2 sqrt(3) cm (the clipped refinement) from an observed point.
    points, _ = depth_to_points(obs.depth_m, obs.K)
    d, _ = cKDTree(points).query(c)
    assert d.max() < 0.06, d.max()
    assert np.median(d) < 0.03
    # The cloud handed on for the collision check is the subsampled observed cloud.
    assert found.cloud_camera.shape == (MC.scene_points, 3)
    assert cKDTree(points).query(found.cloud_camera[:200])[0].max() < 1e-6


def test_hggd_policy_from_a_checkpoint(view_dir, tmp_path):
    from hggd_sim.detectors.registry import load_policy, make_detector, with_settings
    from hggd_sim.postprocess.ranking import TopK

    obs = read_observation(view_dir)
    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "random.pt", HGGD(MC).eval())
    inference = InferenceConfig(heat_threshold=0.0)
    policy = with_settings(load_policy("hggd"), checkpoint=str(path), inference=inference, precision="fp32")
    detector = make_detector(policy)
    assert not detector.privileged
    grasps = detector.detect(obs, np.random.default_rng(0))
    validate_grasps(grasps, ROBOTIQ_2F85, "hggd")
    assert len(grasps) > 0
    timings = detector.last_timings
    stages = {"preprocess", "ghm", "regions", "nmg", "decode"} | {f"post.{n}" for n in policy.pipeline.names}
    assert stages <= set(timings)
    (top_k,) = [s for s in policy.pipeline.stages if isinstance(s, TopK)]
    assert len(grasps) <= top_k.settings.max_grasps
    # What survives is a subset of the network's candidates, in the world frame; a grasp
    # whose fingertips would reach the table is moved back along its approach (grasp x).
    # The same call again, on the runtime the detector chose, gives those candidates.
    found, _ = predict(
        detector.model,
        obs.rgb,
        obs.depth_m,
        obs.K,
        inference,
        np.random.default_rng(0),
        detector.bf16,
        detector.nmg,
        ghm=detector.ghm,
    )
    candidates = obs.T_world_camera @ found.T_camera_grasp
    moved = 0
    for T, s in zip(grasps.T_world_grasp, grasps.score):
        same_rotation = np.abs(candidates[:, :3, :3] - T[:3, :3]).max(axis=(1, 2)) < 1e-6
        back = np.einsum("ni,i->n", candidates[:, :3, 3] - T[:3, 3], T[:3, 0])  # metres moved back
        off_line = np.linalg.norm(candidates[:, :3, 3] - T[:3, 3] - back[:, None] * T[:3, 0], axis=1)
        match = same_rotation & (off_line < 1e-6) & (back > -1e-6) & (back < 0.02)
        assert match.any() and np.isclose(found.score[match], s).any()
        moved += int(not (match & (back < 1e-6)).any())
    assert moved < len(grasps)  # most are returned where the network put them
    # The pipeline saw exactly those candidates as the detector's raw grasps.
    np.testing.assert_allclose(detector.last_raw.T_world_grasp, candidates, atol=1e-9)
    np.testing.assert_allclose(detector.last_raw.score, found.score)


def test_detection_runs_numpy_s_blas_on_one_thread(view_dir, tmp_path, monkeypatch):
    """Spinning OpenBLAS threads would take the cores from torch: detect limits them to one,
    and gives the process its threads back after."""
    from threadpoolctl import threadpool_info

    from hggd_sim.detectors.hggd.detector import Heatmap4DofDetector, HggdDetector, HggdSettings

    def blas_threads() -> list[int]:
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before = blas_threads()
    assert before, "numpy's BLAS is not visible to threadpoolctl"
    path = save_checkpoint(tmp_path / "random.pt", HGGD(MC).eval())
    seen = []
    for cls in (HggdDetector, Heatmap4DofDetector):
        monkeypatch.setattr(cls, "_detect", lambda self, obs, rng: seen.append(blas_threads()))
        cls(HggdSettings(checkpoint=str(path))).detect(read_observation(view_dir), np.random.default_rng(0))
        assert blas_threads() == before
    assert seen == [[1] * len(before)] * 2


def test_nmg_training_centres_are_the_best_or_drawn_from_a_pool(monkeypatch):
    from types import SimpleNamespace

    from hggd_sim.detectors.hggd.regions import Centres

    asked = []

    def fake_centres(heat_logits, heads, depth_m, k, mc, infer, rng):
        asked.append(k)
        heat = np.linspace(1.0, 0.1, k)  # best first, as ghm_centres returns them
        return Centres(*(np.arange(k, dtype=float) for _ in range(5)), heat)

    monkeypatch.setattr(tr, "ghm_centres", fake_centres)
    view = SimpleNamespace(depth_m=None)
    best = tr._predicted_centres(None, None, view, tr.TrainConfig(k_center_train=6), MC, None, None)
    assert asked[-1] == 6 and best.u.tolist() == [0, 1, 2, 3, 4, 5]
    pooled = tr.TrainConfig(k_center_train=6, centre_pool=48)
    rngs = [np.random.default_rng(s) for s in range(5)]
    draws = [tr._predicted_centres(None, None, view, pooled, MC, None, rng) for rng in rngs]
    assert asked[-1] == 48
    for d in draws:
        assert len(d) == 6 and len(set(d.u)) == 6 and d.u.max() < 48
        assert np.all(np.diff(d.heat) < 0)  # still best first
    # Over a few draws, centres beyond the best 6 are taken (each draw has 6 of 48).
    assert max(d.u.max() for d in draws) > 20
    first = tr._predicted_centres(None, None, view, pooled, MC, None, np.random.default_rng(0))
    assert first.u.tolist() == draws[0].u.tolist()
    with pytest.raises(ConfigError) as err:
        tr.TrainConfig(centre_pool=-1).validate()
    assert err.value.field == "centre_pool"
