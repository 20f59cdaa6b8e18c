"""``hggd-sim train``: joint end-to-end training of GHM + NMG on a ``hggd-sim dataset``.

One step takes a batch of views: the GHM's losses on the heatmap and grid targets; then,
per view, NMG regions around (a) ``k_center_train`` centres the GHM predicts, the best ones
or drawn at random from the best ``centre_pool`` (see below), and (b) ``gt_centres``
centres taken at random label centres with the labels' own 2-D attributes, so that NMG gets
useful regions before the heatmap is good (the authors' GPU run could afford 15 epochs of
poor early centres; a CPU run cannot).
Region targets are computed with the current anchors; matched label angles feed anchor
shifting during the first ``shift_epochs`` epochs.

Inference takes the 48 best cells and ranks every region's grasps by NMG's anchor
probability alone, so NMG must score regions around low-heat cells (the 41st of 48, on an
object's edge) as well as the best ones. The authors train on 128 predicted centres per
view; a CPU step affords 6. Taken as the 6 best, NMG never sees the low-heat regions it
meets at inference, and it gives some of them its highest scores (a chord across the
novel large cup's base, from a centre on its edge). ``centre_pool = 48`` draws the 6 at
random from the 48 best instead: the same cost, the inference distribution.

With ``ghm_from`` the GHM is copied from a checkpoint and frozen, and only NMG trains: the
NMG ablations are trained that way, on one shared heatmap. With ``init_from`` every weight
and the anchors start from a checkpoint, and the run trains on with a fresh optimiser and
schedule (continued training, fine-tuning on new data). The settings come from a training
file (:mod:`~hggd_sim.detectors.hggd.train_config`, ``train/*.toml``).

Optimiser: AdamW (weight decay 1e-2), linear warm-up then cosine decay to 5 % of ``lr``,
gradient clipping by value 1. On the CPU the forward passes run under bfloat16 autocast
(the losses in float32), with denormal floats flushed to zero (they made steps several times
slower). Every run folder holds:

* ``last.pt``: model, optimiser, scheduler, step, epoch and anchor state, written
  atomically every ``checkpoint_every`` steps and at the end (``--resume`` continues from
  it: the data order is a function of (seed, epoch) and the per-step randomness of
  (seed, step), so a resumed run continues the same sequence);
* ``model.pt``: the final weights only (what the ``hggd`` policy loads);
* ``losses.csv``: one row per step; ``train-<first step>.rrd``: the same as rerun scalars;
* ``train.json``: the resolved configs, the data, the training file and overrides they came
  from (``recipe``), the hardware, the wall time and why the run stopped (``stopped``:
  ``max_steps``, ``epochs`` or ``patience``).

With ``max_train_views`` the run trains on a seeded subset of the train views
(:func:`~hggd_sim.detectors.hggd.data.nested_subset`). With a ``[validate]`` table whose
``every`` is positive (:class:`~hggd_sim.detectors.hggd.train_config.ValidateConfig`), every
``every`` steps and at the last step the model is validated
(:mod:`~hggd_sim.detectors.hggd.validation`) before any checkpoint of that step, and the run
folder also holds

* ``curve.csv``: one row per validation (:mod:`~hggd_sim.detectors.hggd.curves`);
* ``best.pt``: the weights of the best validation by ``select``, with its ``step``,
  ``select`` and ``value``, written atomically when a validation sets a new best.

After ``patience`` validations in a row without a new best the run stops early: ``last.pt``
and ``model.pt`` are written as at the end of any run. ``last.pt`` carries the validation
bookkeeping and the best weights, so ``--resume`` continues the curve (rows after the
checkpoint's step are dropped), the best so far and the patience count.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from hggd_sim.atomic import atomic_write_json
from hggd_sim.detectors.hggd import curves
from hggd_sim.detectors.hggd.data import TrainView, ViewDataset, nested_subset
from hggd_sim.detectors.hggd.losses import WEIGHTS, focal_loss, heatmap_loss, masked_smooth_l1
from hggd_sim.detectors.hggd.model import (
    HGGD,
    flush_denormals,
    ghm_numpy,
    grasp2d_features,
    load_checkpoint,
    save_checkpoint,
)
from hggd_sim.detectors.hggd.model_config import InferenceConfig, ModelConfig
from hggd_sim.detectors.hggd.regions import (
    Centres,
    gather_regions,
    ghm_centres,
    lift_centres,
    scene_cloud,
)
from hggd_sim.detectors.hggd.targets import one_hot_targets, region_targets
from hggd_sim.detectors.hggd.train_config import TrainConfig, ValidateConfig
from hggd_sim.detectors.hggd.validation import ValidationResult, ValidationState, Validator
from hggd_sim.errors import HggdSimError

LOSS_COLUMNS = (
    "step",
    "epoch",
    "lr",
    "total",
    "heatmap",
    "theta_cls",
    "regression",
    "anchor",
    "offset",
    "regions",
    "seconds",
)


#: The loss parts that train the GHM (left out of the total when it is frozen).
GHM_LOSSES = ("heatmap", "theta_cls", "regression")


@dataclass
class StepResult:
    losses: dict[str, float] = field(default_factory=dict)
    regions: int = 0


def _stack(views: list[TrainView], key) -> torch.Tensor:
    return torch.from_numpy(np.stack([key(v) for v in views]))


def _label_centres(view: TrainView, n: int, config: ModelConfig, rng: np.random.Generator) -> Centres:
    t = view.labels.tuples
    if n == 0 or len(t) == 0:
        return Centres.empty()
    pick = rng.choice(len(t), size=min(n, len(t)), replace=False)
    u = np.clip(np.rint(t.u[pick]), 0, config.width - 1)
    v = np.clip(np.rint(t.v[pick]), 0, config.height - 1)
    half = 0.5 * config.depth_scale_m
    w_lo, w_hi = config.width_unit_px * math.exp(-1.0), config.width_unit_px * math.exp(1.0)
    return Centres(
        u,
        v,
        t.theta[pick],
        np.clip(t.depth_offset_m[pick], -half, half),
        np.clip(t.width_px[pick], w_lo, w_hi),
        np.ones(len(pick)),
    )


def training_step(
    model: HGGD, views: list[TrainView], config: TrainConfig, rng: np.random.Generator, shift_anchors: bool
) -> tuple[torch.Tensor, StepResult]:
    """The total loss of one batch (not yet backpropagated) and its parts."""
    mc = model.config
    device = next(model.parameters()).device
    autocast = torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_bf16(config, device))
    x = _stack(views, lambda v: v.input).to(device)
    if use_bf16(config, device):
        x = x.contiguous(memory_format=torch.channels_last)
    frozen = not any(p.requires_grad for p in model.ghm.parameters())
    with autocast, torch.set_grad_enabled(torch.is_grad_enabled() and not frozen):
        out = model.ghm(x)
    heat_t = _stack(views, lambda v: v.heatmap[None]).to(device)
    grid = {
        k: _stack(views, lambda v, k=k: getattr(v.grid, k)).to(device)
        for k in ("cls", "theta_offset", "width", "depth", "mask")
    }
    mask = grid["mask"]
    parts = {
        "heatmap": heatmap_loss(out["heatmap"], heat_t),
        "theta_cls": focal_loss(out["theta_cls"], grid["cls"], per_positive=True),
        "regression": masked_smooth_l1(out["theta_offset"], grid["theta_offset"], mask)
        + masked_smooth_l1(out["width_offset"], grid["width"], mask)
        + masked_smooth_l1(out["depth_offset"], grid["depth"], mask),
    }
    # NMG regions, from predicted and label centres.
    gamma_a, beta_a = model.nmg.anchors.angles()
    infer = InferenceConfig()
    keys = ("points", "fusion_cells", "fusion_point", "grasp2d", "soft", "offset", "offset_mask")
    batch = {k: [] for k in keys}
    matched = []
    cells_per_image, distinct_points = out["features"][0, 0].numel(), 0
    for b, view in enumerate(views):
        heat_logits, heads = ghm_numpy({k: v.detach() for k, v in out.items()}, b)
        centres = _predicted_centres(heat_logits, heads, view, config, mc, infer, rng)
        centres = Centres.concatenate([centres, _label_centres(view, config.gt_centres, mc, rng)])
        centres = centres[view.depth_m[centres.v.astype(int), centres.u.astype(int)] > 0]
        if len(centres) == 0:
            continue
        centre_m, R0, width_m = lift_centres(centres, view.depth_m, view.K)
        regions = gather_regions(scene_cloud(view.depth_m, view.K, mc, rng), centre_m, R0, width_m, mc, rng)
        if not regions.keep.any():
            continue
        kept = centres[regions.keep]
        tg = region_targets(
            centre_m[regions.keep], R0[regions.keep], view.label_T_camera, gamma_a, beta_a, mc
        )
        matched.append(tg.matched)
        batch["points"].append(regions.points)
        # Into the cells of the whole batch, and into the distinct points of the whole batch.
        batch["fusion_cells"].append(regions.fusion_cells + b * cells_per_image)
        batch["fusion_point"].append(regions.fusion_point + distinct_points)
        distinct_points += len(regions.fusion_cells)
        batch["grasp2d"].append(grasp2d_features(kept, mc))
        batch["soft"].append(tg.soft if mc.multi_label else one_hot_targets(tg.soft))
        batch["offset"].append(tg.offset)
        batch["offset_mask"].append(tg.offset_mask)
    result = StepResult()
    if batch["points"]:
        cat = {k: torch.from_numpy(np.concatenate(v)).to(device) for k, v in batch.items()}
        with autocast:
            logits, offsets = model.local(
                out["features"], cat["points"], cat["fusion_cells"], cat["fusion_point"], cat["grasp2d"]
            )
        if mc.multi_label:
            parts["anchor"] = focal_loss(logits, cat["soft"])
        else:
            has = cat["soft"].sum(dim=1) > 0
            parts["anchor"] = (
                F.cross_entropy(logits.float()[has], cat["soft"][has].argmax(dim=1))
                if has.any()
                else logits.sum() * 0.0
            )
        parts["offset"] = masked_smooth_l1(offsets, cat["offset"], cat["offset_mask"])
        result.regions = len(cat["points"])
        if shift_anchors and mc.anchor_shift and matched:
            model.nmg.anchors.observe(np.concatenate(matched))
    total = sum(WEIGHTS[k] * v for k, v in parts.items() if not (frozen and k in GHM_LOSSES))
    result.losses = {k: float(v.detach()) for k, v in parts.items()}
    result.losses["total"] = float(total.detach())
    return total, result


def _predicted_centres(
    heat_logits: np.ndarray,
    heads: tuple[np.ndarray, ...],
    view: TrainView,
    config: TrainConfig,
    mc: ModelConfig,
    infer: InferenceConfig,
    rng: np.random.Generator,
) -> Centres:
    """NMG's ``k_center_train`` predicted centres of one view: the best, or drawn at random
    (without replacement) from the best ``centre_pool``."""
    if not config.k_center_train:
        return Centres.empty()
    pool = max(config.centre_pool, config.k_center_train)
    centres = ghm_centres(heat_logits, heads, view.depth_m, pool, mc, infer, rng)
    if len(centres) > config.k_center_train:  # only from a pool wider than k_center_train
        centres = centres[np.sort(rng.choice(len(centres), config.k_center_train, replace=False))]
    return centres


def _source_model(model: HGGD, source: Path, what: str, switches: tuple[str, ...] = ()) -> HGGD:
    """The checkpoint ``source``'s model, refused where its config differs from ``model``'s
    outside ``switches``."""
    loaded, _ = load_checkpoint(source)
    ours, theirs = model.config.to_json(), loaded.config.to_json()
    differ = [k for k in ours if k not in switches and ours[k] != theirs.get(k)]
    if differ:
        raise HggdSimError(f"{source}: its model config differs in {differ}; its {what} cannot be reused")
    return loaded


def _freeze_ghm(model: HGGD, source: Path) -> None:
    """Copy the GHM of the checkpoint ``source`` into ``model`` and freeze it."""
    loaded = _source_model(model, source, "GHM", ("fusion", "multi_label", "anchor_shift"))
    model.ghm.load_state_dict(loaded.ghm.state_dict())
    model.ghm.requires_grad_(False)


def use_bf16(config: TrainConfig, device: torch.device) -> bool:
    """bfloat16 autocast and channels-last images: on the CPU where ``config.precision``
    resolves to bf16.

    Float32 keeps the default layout: torch 2.13's CPU backward of the GHM's strided 1x1
    projection crashes in channels-last float32.
    """
    from hggd_sim.detectors.hggd.compute import cpu_info

    if device.type != "cpu":
        return False
    return config.precision == "bf16" or (config.precision == "auto" and cpu_info().native_bf16)


def _lr_factor(step: int, total: int, warmup: int) -> float:
    if step < warmup:
        return (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return 0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def train(
    data: Path | Sequence[Path],
    out: Path,
    config: TrainConfig = TrainConfig(),
    model_config: ModelConfig = ModelConfig(),
    device: str = "cpu",
    resume: bool = False,
    progress: bool = True,
    recipe: Mapping[str, Any] | None = None,
    validation: ValidateConfig = ValidateConfig(),
) -> Path:
    """Train (or resume) a run in ``out``; returns the path of ``model.pt``.

    ``recipe``, the training file and overrides the settings came from
    (:meth:`~hggd_sim.detectors.hggd.train_config.TrainRun.recipe`), is recorded in
    ``train.json`` as it is given. ``validation`` (its ``data`` absolute or from the working
    directory) validates during training where its ``every`` is positive.
    """
    import rerun as rr
    from tqdm import tqdm

    config.validate()
    validation.validate()
    out = Path(out)
    last = out / "last.pt"
    if out.exists() and any(out.iterdir()) and not resume and last.exists():
        raise HggdSimError(
            f"{out}: holds a run already; pass --resume to continue it or choose another --out"
        )
    if device == "cuda" and not torch.cuda.is_available():
        raise HggdSimError("device 'cuda': no CUDA device is available (torch.cuda.is_available() is False)")
    out.mkdir(parents=True, exist_ok=True)
    dataset = ViewDataset(data, "train", model_config)
    available = len(dataset)
    if config.max_train_views:
        if config.max_train_views > available:
            names = ", ".join(map(str, dataset.folders))
            raise HggdSimError(
                f"max_train_views {config.max_train_views}: {names} hold {available} train views"
            )
        dataset = dataset.subset(nested_subset(available, config.max_train_views, config.seed))
    steps_per_epoch = len(dataset) // config.batch_size
    if steps_per_epoch == 0:
        names = ", ".join(map(str, dataset.folders))
        raise HggdSimError(
            f"{names}: {len(dataset)} train views, fewer than one batch of {config.batch_size}"
        )
    total_steps = steps_per_epoch * config.epochs
    if config.max_steps:
        total_steps = min(total_steps, config.max_steps)
    validator = Validator(validation, config) if validation.enabled else None

    from hggd_sim.detectors.hggd.compute import cpu_info

    torch.manual_seed(config.seed)  # after the validator's set-up, so it changes no weight
    model = HGGD(model_config).to(device)
    if config.ghm_from:
        _freeze_ghm(model, Path(config.ghm_from))
    if config.init_from:
        model.load_state_dict(_source_model(model, Path(config.init_from), "weights").state_dict())
    if use_bf16(config, torch.device(device)):
        model = model.to(memory_format=torch.channels_last)
    trained = [p for p in model.parameters() if p.requires_grad]
    optimiser = torch.optim.AdamW(trained, lr=config.lr, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimiser, lambda s: _lr_factor(s, total_steps, config.warmup_steps)
    )
    step, wall_s = 0, 0.0
    state, best_weights = ValidationState(), None
    if resume and last.exists():
        loaded, payload = load_checkpoint(last, device)
        if loaded.config != model_config:
            raise HggdSimError(f"{last}: its model config differs from this run's; use another --out")
        model.load_state_dict(loaded.state_dict())
        optimiser.load_state_dict(payload["optimiser"])
        scheduler.load_state_dict(payload["scheduler"])
        step, wall_s = int(payload["step"]), float(payload.get("wall_s", 0.0))
        torch.set_rng_state(payload["torch_rng"])
        if "validation" in payload:
            state = ValidationState.from_payload(payload["validation"])
            best_weights = payload.get("best_state_dict")

    card = {
        "data": [str(f.resolve()) for f in dataset.folders],
        "train_views": len(dataset),
        "train_views_available": available,
        "train": asdict(config),
        "model": model_config.to_json(),
        "device": device,
        "hardware": f"{cpu_info().describe()}, {torch.get_num_threads()} threads",
        "precision": "bf16" if use_bf16(config, torch.device(device)) else "fp32",
        "torch": torch.__version__,
        "parameters": sum(p.numel() for p in model.parameters()),
        "trained_parameters": sum(p.numel() for p in trained),
        "recipe": dict(recipe or {}),
    }
    new_csv = not (out / "losses.csv").exists() or step == 0
    if not new_csv:  # rows written after the checkpoint were lost with the kill: drop them
        with open(out / "losses.csv", newline="") as f:
            kept = [row for row in csv.DictReader(f) if int(row["step"]) < step]
        with open(out / "losses.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=LOSS_COLUMNS, extrasaction="ignore")
            w.writeheader()
            w.writerows(kept)
    csv_file = open(out / "losses.csv", "w" if new_csv else "a", newline="")
    writer = csv.DictWriter(csv_file, fieldnames=LOSS_COLUMNS, extrasaction="ignore")
    if new_csv:
        writer.writeheader()
    curve_path = out / curves.CURVE_FILE
    if step == 0:
        curve_path.unlink(missing_ok=True)
        (out / "best.pt").unlink(missing_ok=True)
    else:  # rows and a best.pt written after the checkpoint were lost with the kill
        curves.keep_rows_through(curve_path, step)
        if best_weights is not None:
            _restore_best(out / "best.pt", model_config, best_weights, state, validation.select)
    rr.set_strict_mode(True)
    rec = rr.RecordingStream("hggd-sim-train", recording_id=f"{out.resolve()}")
    rec.save(out / f"train-{step:06d}.rrd")

    def checkpoint() -> None:
        extra = {
            "optimiser": optimiser.state_dict(),
            "scheduler": scheduler.state_dict(),
            "step": step,
            "wall_s": wall_s,
            "torch_rng": torch.get_rng_state(),
            "train": asdict(config),
        }
        if validator is not None:
            extra["validation"] = state.to_payload()
            if best_weights is not None:
                extra["best_state_dict"] = best_weights
        save_checkpoint(last, model, extra)

    def validate() -> ValidationResult:
        nonlocal best_weights
        result = validator(model)
        train_loss = state.train_loss()
        new_best = state.record(step, result.value(validation.select), validation.select, result.seconds)
        if new_best:
            best_weights = {k: v.detach().clone() for k, v in model.state_dict().items()}
            save_checkpoint(out / "best.pt", model, _best_payload(state, validation.select))
        row = curves.CurveRow(
            step,
            train_loss,
            result.losses,
            result.cr,
            result.cfr,
            result.as_,
            result.views,
            result.metrics.n_predictions,
            result.seconds,
            new_best,
        )
        curves.append_row(curve_path, row)
        rec.set_time("step", sequence=step)
        for k, v in row.to_row().items():
            if k not in ("step", "best"):
                rec.log(f"validation/{k}", rr.Scalars(float(v)))
        return result

    def patience_spent() -> bool:
        return validator is not None and 0 < validation.patience <= state.since_best

    bar = tqdm(total=total_steps, initial=step, desc="train", unit="step", disable=not progress)
    model.train()
    if config.ghm_from:
        model.ghm.eval()  # frozen: batch norm keeps the source's running statistics
    stopped = "max_steps" if total_steps < steps_per_epoch * config.epochs else "epochs"
    try:
        while step < total_steps:
            if patience_spent():
                stopped = "patience"
                break
            epoch, in_epoch = divmod(step, steps_per_epoch)
            order = np.random.default_rng([config.seed, epoch]).permutation(len(dataset))
            idx = order[in_epoch * config.batch_size : (in_epoch + 1) * config.batch_size]
            t0 = time.perf_counter()
            views = [dataset[int(i)] for i in idx]
            rng = np.random.default_rng([config.seed, 1, step])
            with flush_denormals():  # denormal floats slow the CPU kernels many times over
                loss, result = training_step(
                    model, views, config, rng, shift_anchors=epoch < config.shift_epochs
                )
                if not torch.isfinite(loss):
                    raise HggdSimError(
                        f"step {step}: the loss is {float(loss)} (views {[str(v.path) for v in views]})"
                    )
                optimiser.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_value_(trained, config.clip_value)
                optimiser.step()
            scheduler.step()
            seconds = time.perf_counter() - t0
            wall_s += seconds
            row = dict(
                result.losses,
                step=step,
                epoch=epoch,
                lr=scheduler.get_last_lr()[0],
                regions=result.regions,
                seconds=seconds,
            )
            writer.writerow(row)
            csv_file.flush()
            rec.set_time("step", sequence=step)
            for k, v in result.losses.items():
                rec.log(f"loss/{k}", rr.Scalars(v))
            state.add_step(result.losses["total"])
            step += 1
            bar.update(1)
            bar.set_postfix(loss=f"{result.losses['total']:.3f}", heat=f"{result.losses['heatmap']:.3f}")
            if validator is not None and (step % validation.every == 0 or step == total_steps):
                bar.set_postfix(validation=f"{validation.select} {validate().value(validation.select):.3f}")
            if step % config.checkpoint_every == 0:
                checkpoint()
    finally:
        bar.close()
        csv_file.close()
        rec.flush()
        rec.disconnect()
    checkpoint()
    model.eval()
    final = save_checkpoint(out / "model.pt", model, {"step": step})
    card.update(
        steps=step,
        stopped=stopped,
        wall_s=round(wall_s, 1),
        anchors={"gamma": model.nmg.anchors.gamma.tolist(), "beta": model.nmg.anchors.beta.tolist()},
    )
    if validator is not None:
        card["validate"] = {
            **asdict(validation),
            "views": len(validator.views),
            "validations": len(curves.read_rows(curve_path)) if curve_path.exists() else 0,
            "seconds": round(state.seconds, 1),
            "best": _best_payload(state, validation.select) if state.best_step >= 0 else None,
        }
    atomic_write_json(out / "train.json", card)
    return final


def _best_payload(state: ValidationState, select: str) -> dict[str, Any]:
    return {"step": state.best_step, "select": select, "value": state.best_value}


def _restore_best(
    path: Path,
    model_config: ModelConfig,
    weights: dict[str, torch.Tensor],
    state: ValidationState,
    select: str,
) -> Path:
    """Write ``best.pt`` again from the best weights a checkpoint kept (a killed run may have
    written a later one), leaving torch's random state as it was."""
    with torch.random.fork_rng(devices=[]):
        model = HGGD(model_config)
    model.load_state_dict(weights)
    return save_checkpoint(path, model.eval(), _best_payload(state, select))
