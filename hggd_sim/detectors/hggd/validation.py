"""Validation during training: losses and offline metrics of the model on fixed views.

A :class:`Validator` is made once per run from the ``[validate]`` table
(:class:`~hggd_sim.detectors.hggd.train_config.ValidateConfig`): the views of ``split`` in
the ``data`` folders, at most ``max_views`` of them spread evenly over the list
(:func:`validation_views`), and each view's scene restored once, as ``hggd-sim
eval-offline`` restores it (:func:`~hggd_sim.labels.evaluate.restore_scene`). Called on the
model in training, it puts the model in eval mode and computes

* the validation losses: :func:`~hggd_sim.detectors.hggd.train.training_step` on each
  view alone, without gradients or anchor shifting, with the view's own rng (seed
  :data:`LOSS_SEED`, the scene and view index), so that two validations differ only in
  the weights;
* CR, CFR and AS as ``eval-offline`` computes them for the ``policy`` (by default
  ``hggd``: its detector settings and its pipeline, the paper's post-processing), the
  detector built on a snapshot of the weights
  (:meth:`~hggd_sim.detectors.hggd.detector.HggdDetector.from_model`) and given
  ``eval-offline``'s rng for each view (:data:`DETECT_SEED`). On the same views, a row's
  metrics are those ``eval-offline`` gives the checkpoint of that step.

A validation without a single prediction has no CFR or AS (``eval-offline`` prints nan);
here they count as 0, so that a model that proposes nothing is never the best.
:class:`ValidationState` is the run's bookkeeping (best so far, validations since, the
training loss since the last validation), stored in ``last.pt`` for ``--resume``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from hggd_sim.detectors.hggd.curves import metrics_mean
from hggd_sim.detectors.hggd.data import load_view
from hggd_sim.detectors.hggd.model import HGGD, flush_denormals
from hggd_sim.detectors.hggd.train_config import TrainConfig, ValidateConfig
from hggd_sim.errors import ConfigError, HggdSimError
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.labels.dataset import scene_dirs
from hggd_sim.labels.evaluate import EVAL_GRIPPER, judge_view, read_observation, restore_scene, view_rng
from hggd_sim.labels.offline_metrics import OfflineMetrics, SceneGeometry, pooled

#: The detector's rng of view j of scene k is ``SeedSequence([DETECT_SEED, k, j])``, as
#: ``eval-offline --seed 0`` gives it; the losses' is ``SeedSequence([LOSS_SEED, k, j])``.
DETECT_SEED = 0
LOSS_SEED = 1


@dataclass(frozen=True)
class ValidationView:
    """One view validated on.

    Attributes:
        path: the view folder.
        scene_dir: its scene folder.
        scene: the scene's index (``scene.json``'s ``index``).
        index: the view's place among its scene's views.
    """

    path: Path
    scene_dir: Path
    scene: int
    index: int


def validation_views(folders: Sequence[Path], split: str, max_views: int = 0) -> list[ValidationView]:
    """The views of ``split`` in ``folders`` (scenes and views sorted, folders in order); with
    ``max_views`` (0: all) the ``i * n // max_views``-th of the n views for i < max_views."""
    views = []
    for folder in folders:
        dirs = scene_dirs(Path(folder), split) if (Path(folder) / "scenes").is_dir() else []
        if not dirs:
            raise HggdSimError(f"{folder}: no finished scenes in split '{split}' to validate on")
        for scene_dir in dirs:
            k = int(json.loads((scene_dir / "scene.json").read_text())["index"])
            views += [
                ValidationView(v, scene_dir, k, j) for j, v in enumerate(sorted(scene_dir.glob("view_*")))
            ]
    n = len(views)
    if max_views and max_views < n:
        views = [views[i * n // max_views] for i in range(max_views)]
    return views


def _finite(x: float) -> float:
    return x if math.isfinite(x) else 0.0


@dataclass(frozen=True)
class ValidationResult:
    """One validation.

    Attributes:
        losses: the mean of each loss over the views (``total`` and its parts; a part no
            view had, e.g. NMG's without regions, is missing).
        metrics: CR, CFR and AS of the views, pooled (nan where undefined).
        views: the views validated on.
        seconds: its wall time.
    """

    losses: dict[str, float]
    metrics: OfflineMetrics
    views: int
    seconds: float

    @property
    def cr(self) -> float:
        return _finite(self.metrics.cr)

    @property
    def cfr(self) -> float:
        return _finite(self.metrics.cfr)

    @property
    def as_(self) -> float:
        return _finite(self.metrics.as_)

    def value(self, select: str) -> float:
        """The ``select`` metric (:data:`~hggd_sim.detectors.hggd.train_config.SELECT_METRICS`)."""
        if select == "loss":
            return self.losses["total"]
        if select == "mean":
            return metrics_mean(self.cr, self.cfr, self.as_)
        return {"cr": self.cr, "cfr": self.cfr, "as": self.as_}[select]


def improves(value: float, best: float | None, select: str) -> bool:
    """Whether ``value`` beats ``best`` (None: nothing yet): lower for ``loss``, higher for
    the metrics; a value that is not finite never does."""
    if not math.isfinite(value):
        return False
    if best is None:
        return True
    return value < best if select == "loss" else value > best


@dataclass
class ValidationState:
    """A run's validation bookkeeping, carried through ``last.pt``.

    Attributes:
        best_step: the step of the best validation (-1: none yet).
        best_value: its ``select`` value.
        since_best: validations since the best one.
        last_step: the step of the last validation (-1: none yet).
        train_loss_sum, train_loss_steps: the training losses since the last validation.
        seconds: the wall time of all validations.
    """

    best_step: int = -1
    best_value: float = math.nan
    since_best: int = 0
    last_step: int = -1
    train_loss_sum: float = 0.0
    train_loss_steps: int = 0
    seconds: float = 0.0

    def add_step(self, total_loss: float) -> None:
        self.train_loss_sum += total_loss
        self.train_loss_steps += 1

    def train_loss(self) -> float:
        """The mean training loss since the last validation (nan: no step)."""
        return self.train_loss_sum / self.train_loss_steps if self.train_loss_steps else math.nan

    def record(self, step: int, value: float, select: str, seconds: float) -> bool:
        """Count a validation at ``step``; True where it is a new best."""
        new = improves(value, self.best_value if self.best_step >= 0 else None, select)
        if new:
            self.best_step, self.best_value, self.since_best = step, value, 0
        else:
            self.since_best += 1
        self.last_step, self.train_loss_sum, self.train_loss_steps = step, 0.0, 0
        self.seconds += seconds
        return new

    def to_payload(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_payload(payload: dict) -> ValidationState:
        return ValidationState(**payload)


@contextmanager
def eval_mode(model: torch.nn.Module) -> Iterator[None]:
    """``model`` in eval mode inside the block; every submodule's mode restored after."""
    modes = [(m, m.training) for m in model.modules()]
    model.eval()
    try:
        yield
    finally:
        for m, training in modes:
            m.training = training


class Validator:
    """Validation of a model in training (see the module docstring)."""

    def __init__(
        self,
        config: ValidateConfig,
        train_config: TrainConfig,
        gripper: GripperModel = EVAL_GRIPPER,
    ) -> None:
        from hggd_sim.detectors.registry import detector_class, load_policy

        self.config = config
        self.train_config = train_config
        self.policy = load_policy(config.policy)
        self.detector_class = detector_class(self.policy.detector, self.policy.source)
        if not callable(getattr(self.detector_class, "from_model", None)):
            problem = f"'{config.policy}' runs '{self.policy.detector}', not HGGD on weights in memory"
            raise ConfigError("", "validate.policy", problem)
        self.views = validation_views([Path(d) for d in config.data], config.split, config.max_views)
        scenes = dict.fromkeys(v.scene_dir for v in self.views)
        self.geometry = {d: SceneGeometry.from_scene(restore_scene(d)) for d in scenes}
        self.gripper = gripper

    def __call__(self, model: HGGD) -> ValidationResult:
        t0 = time.perf_counter()
        device = next(model.parameters()).device
        cuda = [device.index or 0] if device.type == "cuda" else []
        with torch.random.fork_rng(devices=cuda), eval_mode(model):
            losses = self.losses(model)
            metrics = self.metrics(model)
        return ValidationResult(losses, metrics, len(self.views), time.perf_counter() - t0)

    def losses(self, model: HGGD) -> dict[str, float]:
        """The mean of each loss of :func:`training_step` over the views, one view at a time."""
        from hggd_sim.detectors.hggd.train import training_step

        sums: dict[str, list[float]] = {}
        with torch.no_grad(), flush_denormals():
            for v in self.views:
                view = load_view(v.path, model.config)
                rng = view_rng(LOSS_SEED, v.scene, v.index)
                _, result = training_step(model, [view], self.train_config, rng, shift_anchors=False)
                for k, x in result.losses.items():
                    sums.setdefault(k, []).append(x)
        return {k: float(np.mean(x)) for k, x in sums.items()}

    def metrics(self, model: HGGD) -> OfflineMetrics:
        """CR, CFR and AS of the policy's detector on ``model``'s weights, pooled over the views."""
        from hggd_sim.detectors.registry import with_pipeline

        raw = self.detector_class.from_model(model, self.policy.settings)
        detector = with_pipeline(self.policy, raw, self.gripper)
        judgements = [
            judge_view(
                detector,
                v.path,
                read_observation(v.path),
                self.geometry[v.scene_dir],
                view_rng(DETECT_SEED, v.scene, v.index),
                self.gripper,
            )
            for v in self.views
        ]
        return pooled(judgements)
