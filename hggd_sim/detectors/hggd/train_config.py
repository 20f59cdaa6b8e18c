"""Training runs as TOML files (``train/<name>.toml``), checked on load like tasks and policies.

A training file::

    description = "one line"
    data = ["data/train"]          # dataset folders; their train views are joined in order
    out = "runs/hggd-1"            # the run folder (``--out`` on the command line wins)
    device = "cpu"                 # "cpu" or "cuda"

    [model]                        # fields of ModelConfig (fusion, multi_label, anchor_shift, ...)
    fusion = true

    [train]                        # fields of TrainConfig
    lr = 1e-3
    init_from = "runs/hggd-1/model.pt"

    [validate]                     # fields of ValidateConfig: validation during training
    data = ["data/val"]
    every = 100

Every field has its default in :class:`TrainFile`, :class:`ModelConfig`,
:class:`TrainConfig` or :class:`ValidateConfig`, and nowhere else. Relative paths (``data``,
``out``, ``train.init_from``, ``train.ghm_from``, ``validate.data``) are taken from the
project root (:data:`hggd_sim.paths.DATA_ROOT`), as a policy's ``checkpoint`` is, so a
training file's ``out`` and the policy that loads ``<out>/model.pt`` name the same file.

``--set KEY=VALUE`` overrides one field by its dotted name (``train.lr=1e-3``,
``model.fusion=false``, ``data=["data/a", "data/b"]``). The value is a TOML literal; text
that is not one is taken as a string (``device=cuda``). Each override is checked like the
file, and an error names the override.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, get_args

from hggd_sim.config import from_table, read_toml, spec_path
from hggd_sim.detectors.hggd.model_config import ModelConfig
from hggd_sim.errors import ConfigError
from hggd_sim.paths import DATA_ROOT, TRAIN_DIR

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class TrainConfig:
    """Training settings.

    Attributes:
        epochs: passes over the train split.
        batch_size: views per step.
        lr, weight_decay: AdamW.
        warmup_steps: linear warm-up of the learning rate.
        clip_value: gradients are clipped to +- this.
        checkpoint_every: steps between ``last.pt`` writes.
        k_center_train: predicted centres per view for NMG (the authors: 128).
        centre_pool: if positive, those centres are drawn at random from the best
            ``centre_pool`` predicted ones (inference takes 48); 0 takes the best.
        gt_centres: label centres per view for NMG (see :mod:`~hggd_sim.detectors.hggd.train`).
        shift_epochs: anchor shifting runs during this many first epochs.
        precision: ``"auto"``, ``"fp32"`` or ``"bf16"`` (bfloat16 autocast for the forward
            passes on the CPU); ``auto`` takes bf16 only where the CPU runs it natively
            (:mod:`~hggd_sim.detectors.hggd.compute`).
        seed: everything random derives from it.
        max_steps: stop after this many steps in all (0: the epochs decide).
        ghm_from: a checkpoint whose GHM is copied and frozen; only NMG trains (the GHM
            losses are still logged, not optimised). This is how the NMG ablations are
            trained: every variant gets the same heatmap and grid heads, so a difference
            between them is the NMG module's alone.
        init_from: a checkpoint whose weights and anchors the model starts from (all of it
            trains, with a new optimiser and learning-rate schedule).
        max_train_views: train on this many of the train views (0: all of them), a subset
            fixed by ``seed``: the first ``max_train_views`` of one seeded permutation
            (:func:`~hggd_sim.detectors.hggd.data.nested_subset`), so with the same seed a
            smaller subset lies inside a larger one (a data-scaling study).
    """

    epochs: int = 3
    batch_size: int = 4
    lr: float = 2e-3
    weight_decay: float = 1e-2
    warmup_steps: int = 50
    clip_value: float = 1.0
    checkpoint_every: int = 100
    k_center_train: int = 6
    centre_pool: int = 0
    gt_centres: int = 6
    shift_epochs: int = 1
    precision: str = "auto"
    seed: int = 0
    max_steps: int = 0
    ghm_from: str = ""
    init_from: str = ""
    max_train_views: int = 0

    def validate(self) -> None:
        from hggd_sim.detectors.hggd.compute import PRECISIONS, check_choice

        check_choice("precision", self.precision, PRECISIONS)
        for name in ("epochs", "batch_size", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ConfigError("", name, "must be at least 1")
        if self.lr <= 0:
            raise ConfigError("", "lr", "must be positive")
        if self.k_center_train < 0 or self.gt_centres < 0:
            raise ConfigError("", "k_center_train/gt_centres", "must be >= 0")
        if self.centre_pool < 0:
            raise ConfigError("", "centre_pool", f"must be >= 0, got {self.centre_pool}")
        if self.shift_epochs < 0:
            raise ConfigError("", "shift_epochs", "must be >= 0")
        if self.max_steps < 0:
            raise ConfigError("", "max_steps", f"must be >= 0 (0: the epochs decide), got {self.max_steps}")
        if self.ghm_from and self.init_from:
            raise ConfigError("", "ghm_from/init_from", "give one of them, not both")
        if self.max_train_views < 0:
            problem = f"must be >= 0 (0: every train view), got {self.max_train_views}"
            raise ConfigError("", "max_train_views", problem)


#: What ``[validate] select`` may name: the validation losses' total (lower is better), or an
#: offline metric or the mean of the three (higher is better).
Select = Literal["loss", "cr", "cfr", "as", "mean"]
SELECT_METRICS: tuple[str, ...] = get_args(Select)


@dataclass(frozen=True)
class ValidateConfig:
    """Validation during training (:mod:`~hggd_sim.detectors.hggd.validation`).

    Attributes:
        data: dataset folders (``hggd-sim dataset --out``) whose ``split`` views are validated on.
        split: the scene split read from those folders.
        every: training steps between validations (0: no validation). The last step is
            validated too.
        max_views: validate on at most this many views (0: all), spread evenly over the
            split's views in their order, the same views at every validation.
        select: what picks ``best.pt``: ``"loss"`` (the validation total loss, lower is
            better), ``"cr"``, ``"cfr"``, ``"as"`` or ``"mean"`` (the mean of the three).
        patience: stop after this many validations in a row without a new best (0: never
            stop early).
        policy: the policy whose detector settings and pipeline give CR, CFR and AS (an
            HGGD policy; its ``checkpoint`` is not read, the weights are those in training).
    """

    data: tuple[str, ...] = ()
    split: Literal["train", "val", "test"] = "val"
    every: int = 0
    max_views: int = 0
    select: Select = "mean"
    patience: int = 0
    policy: str = "hggd"

    def validate(self) -> None:
        for name in ("every", "max_views", "patience"):
            if getattr(self, name) < 0:
                raise ConfigError("", name, f"must be >= 0, got {getattr(self, name)}")
        if self.select not in SELECT_METRICS:
            raise ConfigError("", "select", f"'{self.select}' is not one of {', '.join(SELECT_METRICS)}")
        if self.every and not self.data:
            raise ConfigError("", "data", "must name at least one dataset folder to validate on")

    @property
    def enabled(self) -> bool:
        return self.every > 0


@dataclass(frozen=True)
class TrainFile:
    """The fields of a training file (see the module docstring).

    Attributes:
        description: one line, for people.
        data: dataset folders (``hggd-sim dataset --out``), their train views joined in order.
        out: the run folder; "" leaves it to ``--out``.
        device: ``"cpu"`` or ``"cuda"``.
        model: the network (its ablation switches among its fields).
        train: the optimisation, ``init_from`` and ``ghm_from`` among its fields.
        validate: validation during training, the learning curve and early stopping (the
            ``[validate]`` table; a field, so the file-level check is :meth:`check`).
    """

    description: str = ""
    data: tuple[str, ...] = ()
    out: str = ""
    device: Literal["cpu", "cuda"] = "cpu"
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    validate: ValidateConfig = field(default_factory=ValidateConfig)

    def check(self, source: str) -> None:
        """Raise ConfigError of ``source`` for what no single field can check."""
        if not self.data:
            raise ConfigError(source, "data", "must name at least one dataset folder")


@dataclass(frozen=True)
class TrainRun:
    """A loaded training file, its paths resolved.

    Attributes:
        spec: the file's fields after the overrides; ``data``, ``out``, ``train.init_from``,
            ``train.ghm_from`` and ``validate.data`` are absolute (``out`` stays "" when the
            file has none).
        source: the TOML file it was loaded from.
        overrides: the ``KEY=VALUE`` overrides applied, in order.
    """

    spec: TrainFile
    source: str
    overrides: tuple[str, ...] = ()

    def recipe(self) -> dict[str, Any]:
        """Where this run's settings came from, for ``train.json`` (which also records the
        resolved data, device, model and train values)."""
        return {
            "source": self.source,
            "overrides": list(self.overrides),
            "description": self.spec.description,
        }


def project_path(text: str) -> str:
    """An absolute path: ``text`` as given when absolute, else from the project root."""
    path = Path(text).expanduser()
    return str(path if path.is_absolute() else DATA_ROOT / path)


def _resolved(spec: TrainFile) -> TrainFile:
    t = spec.train
    return replace(
        spec,
        data=tuple(project_path(d) for d in spec.data),
        validate=replace(spec.validate, data=tuple(project_path(d) for d in spec.validate.data)),
        out=project_path(spec.out) if spec.out else "",
        train=replace(
            t,
            init_from=project_path(t.init_from) if t.init_from else "",
            ghm_from=project_path(t.ghm_from) if t.ghm_from else "",
        ),
    )


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"train.lr=1e-3"`` -> ``(["train", "lr"], 0.001)``: the dotted key and its TOML value."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text}", "", "must be KEY=VALUE, e.g. train.lr=1e-3")
    parts = key.split(".")
    if any(not p for p in parts):
        raise ConfigError(f"--set {text}", key, "is not a dotted field name")
    try:
        literal = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        literal = value.strip()
    return parts, literal


def apply_override(table: dict[str, Any], text: str) -> dict[str, Any]:
    """A copy of the parsed TOML ``table`` with the override ``text`` set in it."""
    parts, value = parse_override(text)
    out = dict(table)
    node = out
    for depth, key in enumerate(parts[:-1]):
        child = node.get(key, {})
        if not isinstance(child, dict):
            raise ConfigError(f"--set {text}", ".".join(parts[: depth + 1]), "is not a table")
        node[key] = dict(child)
        node = node[key]
    node[parts[-1]] = value
    return out


def load_train_run(name_or_path: str | Path, overrides: Sequence[str] = ()) -> TrainRun:
    """Load ``train/<name>.toml`` or a TOML path, apply ``overrides`` and check every field."""
    path = spec_path(name_or_path, TRAIN_DIR, "training config")
    table = read_toml(path)
    spec = from_table(TrainFile, table, str(path))
    spec.check(str(path))
    for text in overrides:
        table = apply_override(table, text)
        spec = from_table(TrainFile, table, f"{path} --set {text}")
        spec.check(f"{path} --set {text}")
    return TrainRun(_resolved(spec), str(path), tuple(overrides))


def run_training(run: TrainRun, out: Path | None = None, resume: bool = False, progress: bool = True) -> Path:
    """Train ``run`` into ``out`` (default: the file's ``out``); returns ``model.pt``'s path.

    The checkpoints it starts from and its dataset folders must exist: a missing one is a
    :class:`ConfigError` naming the field (train the stage that writes it first).
    """
    spec = run.spec
    if out is None:
        if not spec.out:
            raise ConfigError(run.source, "out", "no run folder: give `out` in the file or --out")
        out = Path(spec.out)
    folders = [(f"data[{i}]", d) for i, d in enumerate(spec.data)]
    if spec.validate.enabled:
        folders += [(f"validate.data[{i}]", d) for i, d in enumerate(spec.validate.data)]
    for name, folder in folders:
        if not Path(folder).is_dir():
            problem = f"{folder} is not a folder (hggd-sim dataset makes one)"
            raise ConfigError(run.source, name, problem)
    for name in ("init_from", "ghm_from"):
        checkpoint = getattr(spec.train, name)
        if checkpoint and not Path(checkpoint).is_file():
            problem = f"{checkpoint} does not exist (train the run that writes it first)"
            raise ConfigError(run.source, f"train.{name}", problem)

    from hggd_sim.detectors.hggd.train import train

    recipe = run.recipe()
    recipe["out"] = str(Path(out).resolve())
    return train(
        [Path(d) for d in spec.data],
        Path(out),
        spec.train,
        spec.model,
        device=spec.device,
        resume=resume,
        progress=progress,
        recipe=recipe,
        validation=spec.validate,
    )
