"""Training files: the shipped recipe against its cards, overrides, refusals, and a two-stage
run through the command line."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import pytest
import torch
from test_hggd_training import data_dir  # noqa: F401 - the one-view dataset fixture

from hggd_sim.detectors.hggd.model_config import ModelConfig
from hggd_sim.detectors.hggd.train_config import (
    TRAIN_DIR,
    TrainConfig,
    ValidateConfig,
    load_train_run,
    parse_override,
    run_training,
)
from hggd_sim.errors import ConfigError
from hggd_sim.paths import CHECKPOINTS_DIR, DATA_ROOT

#: TrainConfig fields the cards record differently: precision (the cards have ``bf16``) and
#: the paths (the cards have them as typed then).
NOT_COMPARED = {"precision", "bf16", "init_from", "ghm_from"}
STAGES = [f"hggd-{i}" for i in range(1, 5)]
ABLATIONS = {  # training file -> the policy that loads its model
    "ablation-full": "hggd-nmg",
    "ablation-no-fusion": "hggd-no-fusion",
    "ablation-single-label": "hggd-single-label",
    "ablation-uniform-anchors": "hggd-uniform-anchors",
}


def _card(path: Path) -> dict:
    return json.loads(path.read_text())


def _compared(train: dict) -> dict:
    return {k: v for k, v in train.items() if k not in NOT_COMPARED}


def _matches_card(config: TrainConfig, card: dict) -> None:
    """Every field the card records, except precision and paths, is the config's; a field the
    card predates has its default."""
    recorded, ours = _compared(card["train"]), _compared(asdict(config))
    assert set(recorded) <= set(ours)
    assert ours == {k: recorded.get(k, getattr(TrainConfig(), k)) for k in ours}
    assert card["train"]["bf16"] is True and config.precision == "bf16"


def test_every_training_file_loads():
    names = sorted(p.stem for p in TRAIN_DIR.glob("*.toml"))
    assert set(STAGES) | set(ABLATIONS) <= set(names)
    assert ValidateConfig().every == 0  # a file without [validate] trains as it did, unvalidated
    for name in names:
        run = load_train_run(name)
        assert run.source == str(TRAIN_DIR / f"{name}.toml")
        assert run.spec.description and run.spec.out
        assert all(Path(d).is_absolute() for d in run.spec.data) and Path(run.spec.out).is_absolute()


def test_the_shipped_recipe_is_the_cards_runs():
    runs = [load_train_run(name) for name in STAGES]
    for run in runs:
        assert run.spec.data == (str(DATA_ROOT / "data" / "train"),) and run.spec.device == "cpu"
        assert run.spec.train.ghm_from == ""
    # Each stage starts from the model the one before it writes.
    assert runs[0].spec.train.init_from == ""
    for before, after in zip(runs, runs[1:]):
        assert after.spec.train.init_from == str(Path(before.spec.out) / "model.pt")
    # The last stage is the shipped checkpoint's run, the first that of hggd-v1.pt.
    shipped = _card(CHECKPOINTS_DIR / "hggd.train.json")
    _matches_card(runs[3].spec.train, shipped)
    assert asdict(runs[3].spec.model) == shipped["model"]
    v1 = _card(CHECKPOINTS_DIR / "hggd-v1.train.json")
    _matches_card(runs[0].spec.train, v1)
    assert asdict(runs[0].spec.model) == v1["model"]
    # Stage 3 has the last stage's schedule with its own seed (the model card's commands).
    three, four = asdict(runs[2].spec.train), asdict(runs[3].spec.train)
    assert {k for k in three if three[k] != four[k]} == {"seed", "init_from"}
    assert (three["seed"], four["seed"]) == (6, 9)
    two = runs[1].spec.train
    assert (two.lr, two.max_steps, two.seed, two.shift_epochs, two.centre_pool) == (1e-3, 1600, 1, 0, 0)


def test_the_ablation_files_are_their_cards_runs_and_feed_their_policies():
    from hggd_sim.detectors.registry import load_policy

    cards = DATA_ROOT / "train" / "cards"
    switches = set()
    for name, policy in ABLATIONS.items():
        run = load_train_run(name)
        card = _card(cards / f"{name}.train.json")
        _matches_card(run.spec.train, card)
        assert asdict(run.spec.model) == card["model"]
        assert run.spec.train.ghm_from == str(CHECKPOINTS_DIR / "hggd-v1.pt")
        assert Path(run.spec.train.ghm_from).is_file()
        settings = load_policy(DATA_ROOT / "policies" / "ablation" / f"{policy}.toml").settings
        assert settings.checkpoint_path() == Path(run.spec.out) / "model.pt"
        switches |= {k for k, v in asdict(run.spec.model).items() if v != getattr(ModelConfig(), k)}
    assert switches == {"fusion", "multi_label", "anchor_shift"}


def test_overrides_apply_in_order_and_are_recorded():
    run = load_train_run(
        "hggd-4",
        [
            "train.lr=5e-4",
            "model.fusion=false",
            "device=cuda",
            'data=["data/a", "/abs/b"]',
            "train.seed=3",
            "train.seed=4",
            'train.init_from="runs/x/model.pt"',
        ],
    )
    s = run.spec
    assert s.train.lr == 5e-4 and s.train.seed == 4 and s.train.centre_pool == 48
    assert s.model.fusion is False and s.model.multi_label is True and s.device == "cuda"
    assert s.data == (str(DATA_ROOT / "data" / "a"), "/abs/b")
    assert s.train.init_from == str(DATA_ROOT / "runs" / "x" / "model.pt")
    assert run.overrides[-1] == 'train.init_from="runs/x/model.pt"' and len(run.overrides) == 7
    recipe = run.recipe()
    assert recipe["source"] == str(TRAIN_DIR / "hggd-4.toml") and recipe["overrides"] == list(run.overrides)
    assert parse_override("train.lr = 1e-3") == (["train", "lr"], 1e-3)
    assert parse_override("out=runs/y") == (["out"], "runs/y")  # not a TOML literal: a string


@pytest.mark.parametrize(
    ("override", "field", "problem"),
    [
        ("train.lrr=1", "train.lrr", "unknown field"),
        ("modle.fusion=false", "modle", "unknown field"),
        ("train.lr=-1", "train.lr", "must be positive"),
        ("train.lr=fast", "train.lr", "must be a number"),
        ("train.max_steps=1.5", "train.max_steps", "must be an integer"),
        ("model.fusion=1", "model.fusion", "true or false"),
        ("train.precision=fp16", "train.precision", "must be one of"),
        ("device=tpu", "device", "not one of"),
        ("train.lr.x=1", "train.lr", "is not a table"),
        ('train.ghm_from="a.pt"', "train.ghm_from/init_from", "not both"),
        ("train.lr", "", "KEY=VALUE"),
        ("train..lr=1", "train..lr", "dotted field name"),
        ("train.max_train_views=-1", "train.max_train_views", "must be >= 0"),
        ("validate.every=5", "validate.data", "at least one dataset folder"),
        ("validate.evry=5", "validate.evry", "unknown field"),
        ("validate.every=-1", "validate.every", "must be >= 0"),
        ("validate.max_views=-2", "validate.max_views", "must be >= 0"),
        ("validate.patience=-1", "validate.patience", "must be >= 0"),
        ("validate.select=best", "validate.select", "not one of loss, cr, cfr, as, mean"),
        ("validate.split=dev", "validate.split", "not one of train, val, test"),
        ("validate.data=data/val", "validate.data", "must be an array"),
    ],
)
def test_a_bad_override_is_refused_by_name(override, field, problem):
    with pytest.raises(ConfigError) as err:
        load_train_run("hggd-2", [override])
    assert err.value.field == field and problem in err.value.problem
    assert f"--set {override}" in err.value.source


@pytest.mark.parametrize(
    ("body", "field", "problem"),
    [
        ('data = ["d"]\nepochs = 3', "epochs", "unknown field"),
        ('data = ["d"]\n[train]\nlearning_rate = 1e-3', "train.learning_rate", "unknown field"),
        ('data = ["d"]\n[model]\nfusion = "no"', "model.fusion", "true or false"),
        ('data = ["d"]\n[model]\nheight = 100', "model.height/width", "multiples"),
        ('data = "d"', "data", "must be an array"),
        ('out = "runs/x"', "data", "at least one dataset folder"),
        ('data = ["d"]\n[train]\nepochs = 0', "train.epochs", "at least 1"),
        ('data = ["d"]\n[train]\nmax_steps = -5', "train.max_steps", "must be >= 0"),
        ('data = ["d"]\n[validate]\nevery = 100', "validate.data", "at least one dataset folder"),
        ('data = ["d"]\n[validate]\ndata = ["v"]\nselect = "CR"', "validate.select", "not one of"),
        ('data = ["d"]\nvalidate = 3', "validate", "must be a table"),
        (
            'data = ["d"]\n[train]\ninit_from = "a.pt"\nghm_from = "b.pt"',
            "train.ghm_from/init_from",
            "not both",
        ),
        ('data = ["d"\n', "", "not valid TOML"),
    ],
)
def test_a_bad_file_is_refused_with_file_and_field(tmp_path, body, field, problem):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(ConfigError) as err:
        load_train_run(path)
    assert (err.value.source, err.value.field) == (str(path), field) and problem in err.value.problem


def test_a_name_that_is_no_file_lists_the_files():
    with pytest.raises(ConfigError, match="no training config 'hggd-9'; available: .*hggd-1, hggd-2"):
        load_train_run("hggd-9")


def test_relative_paths_are_the_project_s_not_the_working_directory_s(tmp_path, monkeypatch):
    path = tmp_path / "rel.toml"
    path.write_text(
        'data = ["data/train"]\nout = "runs/r"\n[train]\nghm_from = "assets/checkpoints/hggd-v1.pt"\n'
        '[validate]\ndata = ["data/val"]\nevery = 50\n'
    )
    monkeypatch.chdir(tmp_path)
    spec = load_train_run(path).spec
    assert spec.data == (str(DATA_ROOT / "data" / "train"),) and spec.out == str(DATA_ROOT / "runs" / "r")
    assert spec.validate.data == (str(DATA_ROOT / "data" / "val"),)
    assert (spec.validate.split, spec.validate.select, spec.validate.patience) == ("val", "mean", 0)
    assert spec.train.ghm_from == str(CHECKPOINTS_DIR / "hggd-v1.pt")


def test_missing_inputs_are_named_before_training(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    path = tmp_path / "stage.toml"
    path.write_text(f'data = ["{data}"]\n[train]\ninit_from = "{tmp_path / "none.pt"}"\n')
    with pytest.raises(ConfigError) as err:
        run_training(load_train_run(path))
    assert (err.value.source, err.value.field) == (str(path), "out")
    with pytest.raises(ConfigError) as err:
        run_training(load_train_run(path), tmp_path / "run")
    assert err.value.field == "train.init_from" and "does not exist" in err.value.problem
    with pytest.raises(ConfigError) as err:
        run_training(load_train_run(path, [f'data=["{data}", "{tmp_path / "nothing"}"]']), tmp_path / "run")
    assert err.value.field == "data[1]"
    no_val = [f'validate.data=["{tmp_path / "nothing"}"]', "validate.every=10", 'train.init_from=""']
    with pytest.raises(ConfigError) as err:
        run_training(load_train_run(path, no_val), tmp_path / "run")
    assert err.value.field == "validate.data[0]" and "is not a folder" in err.value.problem
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_two_stages_through_the_command_line(data_dir, tmp_path, capsys):  # noqa: F811
    from hggd_sim.cli import main
    from hggd_sim.detectors.hggd.curves import CURVE_FILE, read_rows
    from hggd_sim.detectors.hggd.model import load_checkpoint

    first, second = tmp_path / "stage-1.toml", tmp_path / "stage-2.toml"
    common = 'batch_size = 1\nk_center_train = 2\ngt_centres = 2\nwarmup_steps = 1\nprecision = "fp32"\n'
    first.write_text(f'data = ["{data_dir}"]\nout = "{tmp_path / "one"}"\n[train]\nmax_steps = 3\n{common}')
    second.write_text(
        f'data = ["{data_dir}"]\n[train]\nmax_steps = 1\nshift_epochs = 0\n'
        f'init_from = "{tmp_path / "one" / "model.pt"}"\n{common}'
    )
    assert main(["train", str(first), "--set", "train.max_steps=1"]) == 0
    validate = [f"validate.data=['{data_dir}']", "validate.split=train", "validate.every=1"]
    two = ["train.lr=1e-9", *validate]
    capsys.readouterr()
    assert main(["train", str(second), "--out", str(tmp_path / "two"), *(f"--set={o}" for o in two)]) == 0
    assert f"hggd-sim train-curve {tmp_path / 'two'}" in capsys.readouterr().out
    assert [r.step for r in read_rows(tmp_path / "two" / CURVE_FILE)] == [1]
    assert not (tmp_path / "one" / CURVE_FILE).exists()
    for stage, out, overrides, steps in [
        (first, tmp_path / "one", ["train.max_steps=1"], 1),
        (second, tmp_path / "two", two, 1),
    ]:
        card = _card(out / "train.json")
        assert card["recipe"]["source"] == str(stage) and card["recipe"]["overrides"] == overrides
        assert card["recipe"]["out"] == str(out.resolve()) and card["steps"] == steps
        assert card["data"] == [str(data_dir.resolve())] and card["precision"] == "fp32"
    card = _card(tmp_path / "two" / "train.json")
    assert card["train"]["init_from"] == str(tmp_path / "one" / "model.pt") and card["train"]["lr"] == 1e-9
    # The second stage starts at the first stage's weights and anchors (one step at lr 1e-9).
    one, _ = load_checkpoint(tmp_path / "one" / "model.pt")
    two, _ = load_checkpoint(tmp_path / "two" / "model.pt")
    torch.testing.assert_close(two.nmg.anchors.gamma, one.nmg.anchors.gamma)
    for (k, a), b in zip(two.state_dict().items(), one.state_dict().values()):
        if a.is_floating_point() and "running" not in k:
            torch.testing.assert_close(a, b, atol=1e-6, rtol=0, msg=k)
    capsys.readouterr()
    assert main(["train", str(second), "--out", str(tmp_path / "bad"), "--set", "train.lrr=1"]) == 2
    err = capsys.readouterr().err
    assert str(second) in err and "--set train.lrr=1" in err and "'train.lrr': unknown field" in err
