"""Validation during training: the validator against eval-offline, curve rows, best.pt, early
stopping, and a killed run resumed."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from test_hggd_training import data_dir  # noqa: E402, F401 - the one-view dataset fixture

from hggd_sim.detectors.hggd import curves  # noqa: E402
from hggd_sim.detectors.hggd import train as tr  # noqa: E402
from hggd_sim.detectors.hggd.model import HGGD, load_checkpoint  # noqa: E402
from hggd_sim.detectors.hggd.model_config import ModelConfig  # noqa: E402
from hggd_sim.detectors.hggd.train_config import ValidateConfig  # noqa: E402
from hggd_sim.detectors.hggd.validation import (  # noqa: E402
    ValidationState,
    Validator,
    improves,
    validation_views,
)
from hggd_sim.errors import ConfigError, HggdSimError  # noqa: E402
from hggd_sim.labels.evaluate import evaluate_offline  # noqa: E402
from hggd_sim.labels.offline_metrics import OfflineMetrics  # noqa: E402
from hggd_sim.paths import POLICIES_DIR  # noqa: E402

MC = ModelConfig()
STEPS = tr.TrainConfig(
    epochs=10, batch_size=1, k_center_train=2, gt_centres=2, warmup_steps=1, checkpoint_every=1, max_steps=2
)


def _policy(tmp_path, name: str, **settings: str) -> str:
    """policies/hggd.toml with some of its [settings] set (TOML literals), as a file."""
    lines = "".join(f"{k} = {v}\n" for k, v in settings.items())
    text = (POLICIES_DIR / "hggd.toml").read_text().replace("[settings]\n", f"[settings]\n{lines}", 1)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return str(path)


def _on(data_dir, **fields) -> ValidateConfig:  # noqa: F811
    return ValidateConfig(data=(str(data_dir),), split="train", **fields)


def _states(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def _same_weights(a: dict, b: dict) -> bool:
    return all(torch.equal(a[k], b[k]) for k in a)


def test_the_validator_leaves_the_model_as_it_was_and_repeats_itself(data_dir, tmp_path):  # noqa: F811
    policy = _policy(tmp_path, "torch", runtime='"torch"', precision='"fp32"')
    validator = Validator(_on(data_dir, every=1, policy=policy), STEPS)
    torch.manual_seed(0)
    model = HGGD(MC).train()
    model.ghm.eval()  # as a run on a frozen GHM keeps it
    before = _states(model)
    first = validator(model)
    assert model.training and not model.ghm.training and model.nmg.training
    assert _same_weights(before, _states(model))  # batch-norm statistics included
    assert all(p.is_contiguous() for p in model.parameters())  # the training layout
    assert first.views == 1 and first.seconds > 0
    assert set(first.losses) == {"total", *tr.WEIGHTS} and all(map(math.isfinite, first.losses.values()))
    assert first.metrics.n_predictions > 0
    for x in (first.cr, first.cfr, first.as_, first.value("mean")):
        assert 0.0 <= x <= 1.0
    assert first.value("loss") == first.losses["total"]
    # Fixed randomness per view: the same weights give the same validation.
    again = validator(model)
    assert again.losses == first.losses and again.metrics == first.metrics
    with pytest.raises(ConfigError) as err:
        Validator(_on(data_dir, every=1, policy="antipodal"), STEPS)
    assert err.value.field == "validate.policy"
    with pytest.raises(HggdSimError, match="no finished scenes in split 'val'"):
        Validator(replace(_on(data_dir, every=1), split="val"), STEPS)


def test_validation_views_are_spread_and_fixed(data_dir):  # noqa: F811
    (one,) = validation_views([data_dir], "train")
    assert one.scene == 0 and one.index == 0 and one.path.name == "view_00"
    joined = validation_views([data_dir] * 5, "train")
    assert len(joined) == 5
    picked = validation_views([data_dir] * 5, "train", max_views=2)
    assert picked == [joined[0], joined[2]] == validation_views([data_dir] * 5, "train", max_views=2)
    assert validation_views([data_dir] * 5, "train", max_views=9) == joined


def test_best_is_strictly_better_and_the_state_counts_since_it():
    assert improves(0.5, None, "cr") and not improves(math.nan, None, "cr")
    assert improves(0.6, 0.5, "mean") and not improves(0.5, 0.5, "mean") and not improves(0.4, 0.5, "as")
    assert improves(0.4, 0.5, "loss") and not improves(0.6, 0.5, "loss")
    state = ValidationState()
    state.add_step(2.0)
    state.add_step(4.0)
    assert state.train_loss() == 3.0
    assert [state.record(s, v, "cr", 1.0) for s, v in [(1, 0.2), (2, 0.2), (3, 0.3), (4, 0.1)]] == [
        True,
        False,
        True,
        False,
    ]
    assert (state.best_step, state.best_value, state.since_best, state.last_step) == (3, 0.3, 1, 4)
    assert math.isnan(state.train_loss()) and state.seconds == 4.0
    assert ValidationState.from_payload(state.to_payload()) == state


def test_a_run_s_validation_is_eval_offline_of_its_best_pt(data_dir, tmp_path):  # noqa: F811
    """The default policy, hggd, on a run's last step: the row's CR, CFR and AS are what
    eval-offline gives best.pt, and its train loss is the mean of the steps before it."""
    out = tmp_path / "run"
    tr.train(data_dir, out, STEPS, MC, progress=False, validation=_on(data_dir, every=2))
    (row,) = curves.read_rows(out / curves.CURVE_FILE)
    assert (row.step, row.views, row.best) == (2, 1, True)
    with open(out / "losses.csv", newline="") as f:
        totals = [float(r["total"]) for r in csv.DictReader(f)]
    assert row.train_loss == pytest.approx(np.mean(totals), rel=1e-9)
    assert all(math.isfinite(v) for v in row.val_losses.values())
    for x in (row.cr, row.cfr, row.as_, row.mean):
        assert 0.0 <= x <= 1.0
    best, payload = load_checkpoint(out / "best.pt")
    assert (payload["step"], payload["select"]) == (2, "mean")
    assert payload["value"] == pytest.approx(row.mean, abs=1e-12)
    policy = _policy(tmp_path, "best", checkpoint=json.dumps(str(out / "best.pt")))
    report = evaluate_offline(data_dir, "train", policy)
    assert (report.metrics.cr, report.metrics.cfr, report.metrics.as_) == pytest.approx(
        (row.cr, row.cfr, row.as_), abs=1e-12
    )
    assert report.metrics.n_predictions == row.predictions
    card = json.loads((out / "train.json").read_text())
    assert card["stopped"] == "max_steps" and card["validate"]["best"] == {
        "step": 2,
        "select": "mean",
        "value": payload["value"],
    }
    assert card["validate"]["views"] == 1 and card["validate"]["validations"] == 1
    # Validating changed nothing in the training: the same weights as a run without it.
    tr.train(data_dir, tmp_path / "plain", STEPS, MC, progress=False)
    plain, _ = load_checkpoint(tmp_path / "plain" / "model.pt")
    assert _same_weights(_states(plain), _states(load_checkpoint(out / "model.pt")[0]))
    assert _same_weights(_states(plain), _states(best))
    assert (
        not (tmp_path / "plain" / curves.CURVE_FILE).exists()
        and not (tmp_path / "plain" / "best.pt").exists()
    )


class _Scripted:
    """Validator stand-in: each call's CR from ``script`` (then 0), the val loss 1.0; the
    weights of each call are kept."""

    def __init__(self, script) -> None:
        self.script, self.calls, self.weights = list(script), 0, []
        self.views = [None]

    def __call__(self, model):
        cr = self.script[self.calls] if self.calls < len(self.script) else 0.0
        self.calls += 1
        self.weights.append(_states(model))
        return tr.ValidationResult({"total": 1.0}, OfflineMetrics(cr, 0.5, 0.5, 10, 10), 1, 0.01)


def _scripted(monkeypatch, script) -> _Scripted:
    fake = _Scripted(script)
    monkeypatch.setattr(tr, "Validator", lambda config, train_config: fake)
    return fake


def test_rows_at_every_step_and_the_last_and_best_pt_holds_the_best_row(data_dir, tmp_path, monkeypatch):  # noqa: F811
    fake = _scripted(monkeypatch, [0.2, 0.6, 0.4])
    out = tmp_path / "run"
    config = replace(STEPS, max_steps=5, checkpoint_every=10)
    tr.train(data_dir, out, config, MC, progress=False, validation=_on(data_dir, every=2, select="cr"))
    rows = curves.read_rows(out / curves.CURVE_FILE)
    assert [r.step for r in rows] == [2, 4, 5]  # every 2 steps, and the last step
    assert [r.best for r in rows] == [True, True, False]
    assert [r.cr for r in rows] == [0.2, 0.6, 0.4]
    best, payload = load_checkpoint(out / "best.pt")
    assert (payload["step"], payload["select"], payload["value"]) == (4, "cr", 0.6)
    # best.pt holds the weights of step 4's validation, not those of the end (model.pt).
    assert _same_weights(_states(best), fake.weights[1])
    final, _ = load_checkpoint(out / "model.pt")
    assert _same_weights(_states(final), fake.weights[2]) and not _same_weights(
        fake.weights[1], fake.weights[2]
    )
    card = json.loads((out / "train.json").read_text())
    assert card["steps"] == 5 and card["stopped"] == "max_steps"
    assert card["validate"]["best"] == {"step": 4, "select": "cr", "value": 0.6}


def test_patience_stops_a_run_whose_metric_cannot_improve(data_dir, tmp_path, monkeypatch):  # noqa: F811
    """CR is the same at every validation: the first is the best, and no later one is (an
    equal value is no new best), so with patience 2 the run stops after the third."""
    fake = _scripted(monkeypatch, [0.3] * 10)
    out = tmp_path / "run"
    config = replace(STEPS, max_steps=10, checkpoint_every=10)
    validation = _on(data_dir, every=1, select="cr", patience=2)
    tr.train(data_dir, out, config, MC, progress=False, validation=validation)
    rows = curves.read_rows(out / curves.CURVE_FILE)
    assert [(r.step, r.best) for r in rows] == [(1, True), (2, False), (3, False)]
    assert fake.calls == 3
    card = json.loads((out / "train.json").read_text())
    assert card["steps"] == 3 and card["stopped"] == "patience"
    assert card["validate"]["best"] == {"step": 1, "select": "cr", "value": 0.3}
    assert (
        load_checkpoint(out / "model.pt")[1]["step"] == 3 and load_checkpoint(out / "last.pt")[1]["step"] == 3
    )
    # Resuming a run that stopped for patience trains no further.
    tr.train(data_dir, out, config, MC, resume=True, progress=False, validation=validation)
    assert fake.calls == 3 and json.loads((out / "train.json").read_text())["stopped"] == "patience"


def test_a_killed_and_resumed_run_has_the_unbroken_run_s_curve(data_dir, tmp_path, monkeypatch):  # noqa: F811
    """Real validation losses pick best.pt (select = loss), the metrics are stubbed out; the run
    dies in its fourth step, after a checkpoint at step 2 and a validation at step 3."""
    monkeypatch.setattr(Validator, "metrics", lambda self, model: OfflineMetrics(0.5, 0.5, 0.5, 1, 1))
    config = replace(STEPS, max_steps=5, checkpoint_every=2)
    validation = _on(data_dir, every=1, select="loss", patience=3)
    straight = tmp_path / "straight"
    tr.train(data_dir, straight, config, MC, progress=False, validation=validation)
    want = curves.read_rows(straight / curves.CURVE_FILE)
    assert [r.step for r in want] == [1, 2, 3, 4, 5]

    out = tmp_path / "run"
    real, calls = tr.training_step, []

    def dies_at_step_3(*args, **kwargs):
        if torch.is_grad_enabled():  # a training step, not a validation's
            if len(calls) == 3:
                raise RuntimeError("killed")
            calls.append(1)
        return real(*args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tr, "training_step", dies_at_step_3)
        with pytest.raises(RuntimeError, match="killed"):
            tr.train(data_dir, out, config, MC, progress=False, validation=validation)
    assert [r.step for r in curves.read_rows(out / curves.CURVE_FILE)] == [1, 2, 3]
    assert load_checkpoint(out / "last.pt")[1]["step"] == 2
    # What the kill left after the checkpoint: step 3's row, and a best.pt of other weights.
    torch.manual_seed(5)
    tr.save_checkpoint(out / "best.pt", HGGD(MC), {"step": 3, "select": "loss", "value": -1.0})
    tr.train(data_dir, out, config, MC, resume=True, progress=False, validation=validation)
    got = curves.read_rows(out / curves.CURVE_FILE)
    assert [(r.step, r.best) for r in got] == [(r.step, r.best) for r in want]
    for a, b in zip(got, want):
        assert a.val_loss == pytest.approx(b.val_loss, rel=1e-5)
        assert a.train_loss == pytest.approx(b.train_loss, rel=1e-5)
    ours, theirs = load_checkpoint(out / "best.pt"), load_checkpoint(straight / "best.pt")
    assert ours[1]["step"] == theirs[1]["step"] and ours[1]["value"] == pytest.approx(
        theirs[1]["value"], rel=1e-5
    )
    for (k, a), b in zip(ours[0].state_dict().items(), theirs[0].state_dict().values()):
        torch.testing.assert_close(a, b, msg=k)
    card, reference = (json.loads((d / "train.json").read_text()) for d in (out, straight))
    assert card["validate"]["best"]["step"] == reference["validate"]["best"]["step"]
    assert card["stopped"] == reference["stopped"] and card["steps"] == reference["steps"]
