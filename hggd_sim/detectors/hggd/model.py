"""HGGD = GHM + NMG: the local stage glue, inference in the camera frame, and checkpoints.

:func:`predict` runs the whole detector on one RGB-D image and returns camera-frame grasps
before the collision check (that, and the world frame, are the policy's:
:mod:`.detector`), with the wall time of each stage.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from hggd_sim.atomic import TMP_SUFFIX
from hggd_sim.detectors.hggd.ghm import GHM, preprocess
from hggd_sim.detectors.hggd.model_config import InferenceConfig, ModelConfig
from hggd_sim.detectors.hggd.nmg import NMG
from hggd_sim.detectors.hggd.regions import (
    Centres,
    gather_regions,
    ghm_centres,
    lift_centres,
    scene_cloud,
)
from hggd_sim.detectors.hggd.targets import anchor_rotations
from hggd_sim.errors import HggdSimError

CHECKPOINT_FORMAT = "hggd-sim hggd checkpoint v1"


@contextmanager
def flush_denormals() -> Iterator[None]:
    """Flush denormal floats to zero inside the block (and restore IEEE behaviour after).

    Trained weights hold denormals; on the CPU they make the GHM 10-40x slower (measured:
    3.3 s -> 83 ms per forward). The CPU flag is per thread and would otherwise change the
    numerics of everything else in the process (MuJoCo, NumPy), so it is scoped.
    """
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


_THREADPOOLS = None


@contextmanager
def single_thread_blas() -> Iterator[None]:
    """NumPy's BLAS (OpenBLAS) on one thread inside the block.

    After a large product OpenBLAS's worker threads spin for a while, waiting for more work.
    On a 2-core CPU they take the cores from torch's next GHM pass (measured: the
    ``heatmap-4dof`` GHM took 101 ms per call against 34 ms with one BLAS thread). The NumPy
    work of a detection is small, so it loses nothing on one thread.
    """
    global _THREADPOOLS
    from threadpoolctl import ThreadpoolController

    if _THREADPOOLS is None:
        _THREADPOOLS = ThreadpoolController()
    with _THREADPOOLS.limit(limits=1, user_api="blas"):
        yield


class HGGD(nn.Module):
    """The two stages; ``local`` runs NMG on regions of a batch of images."""

    def __init__(self, config: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        config.validate()
        self.config = config
        self.ghm = GHM(config)
        self.nmg = NMG(config)

    def local(
        self,
        features: Tensor,
        points: Tensor,
        fusion_cells: Tensor,
        fusion_point: Tensor,
        grasp2d: Tensor,
        nmg: Callable | None = None,
    ) -> tuple[Tensor, Tensor]:
        """NMG logits (R, A) and offsets (R, A, 3).

        Args:
            features: (B, C, rows, cols) GHM semantic features.
            points: (R, N_g, 3) region points in R0.
            fusion_cells: (P, k) int64 grid cells of P distinct points, as indices into the
                B * rows * cols cells of the batch (``b * rows * cols + row * cols + col``).
            fusion_point: (R, N_g) int64, the row of ``fusion_cells`` of each region point.
            grasp2d: (R, 3) :func:`grasp2d_features`.
            nmg: the generator to run (default ``self.nmg``; inference passes a
                :class:`~hggd_sim.detectors.hggd.nmg.FusedNMG`).
        """
        semantic = None
        if self.config.fusion:
            cells = features.flatten(2).transpose(1, 2).reshape(-1, features.shape[1])  # (B * G, C)
            # Each distinct point's max over its k cells, then handed to every region holding it.
            pooled = cells[fusion_cells].amax(dim=1)  # (P, C)
            semantic = pooled[fusion_point]  # (R, N_g, C)
        return (nmg or self.nmg)(points, semantic, grasp2d)


def grasp2d_features(centres: Centres, config: ModelConfig) -> np.ndarray:
    """(M, 3) float32 NMG's 2-D grasp embedding input [theta, width / 50 px, shift / 40 mm]."""
    return np.stack(
        [
            centres.theta,
            centres.width_px / config.width_unit_px,
            centres.depth_shift_m / config.depth_scale_m,
        ],
        axis=1,
    ).astype(np.float32)


@dataclass
class InferenceTrace:
    """What one :func:`predict` call saw and thought, filled in by it (for recordings).

    Attributes:
        heat_logits: (h, w) float32 GHM heat logits, at the GHM's output resolution.
        centre_m: (R, 3) camera-frame centres of the NMG regions, metres.
        radius_m: (R,) their ball-query radii, metres.
        heat: (R,) the GHM heat (probability) of each region's centre.
    """

    heat_logits: np.ndarray | None = None
    centre_m: np.ndarray | None = None
    radius_m: np.ndarray | None = None
    heat: np.ndarray | None = None


@dataclass(frozen=True)
class CameraGrasps:
    """Grasps in the camera frame, best first.

    Attributes: T_camera_grasp (N, 4, 4), width_m (N,), score (N,), heat (N,) of their centres,
    and cloud_camera (P, 3), the subsampled scene cloud the regions were cut from.
    """

    T_camera_grasp: np.ndarray
    width_m: np.ndarray
    score: np.ndarray
    heat: np.ndarray
    cloud_camera: np.ndarray


def ghm_numpy(out: dict[str, Tensor], b: int) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The heat logits (H, W) and the four grid heads of image b as float32 arrays."""
    heads = [
        out[k][b].float().cpu().numpy() for k in ("theta_cls", "theta_offset", "depth_offset", "width_offset")
    ]
    return out["heatmap"][b, 0].float().cpu().numpy(), heads


@flush_denormals()
def predict(
    model: HGGD,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    K: np.ndarray,
    config: InferenceConfig,
    rng: np.random.Generator,
    bf16: bool = True,
    nmg: Callable | None = None,
    trace: InferenceTrace | None = None,
    ghm: Callable | None = None,
) -> tuple[CameraGrasps, dict[str, float]]:
    """Detect grasps in one image (model in eval mode). Returns grasps and stage seconds.

    ``nmg`` replaces ``model.nmg`` (e.g. its :class:`~hggd_sim.detectors.hggd.nmg.FusedNMG`),
    ``ghm`` replaces ``model.ghm`` (e.g. :class:`~hggd_sim.detectors.hggd.ov_runtime.OpenVinoGHM`).
    ``trace``, if given, is filled with the heat map and the regions.
    """
    mc = model.config
    timings: dict[str, float] = {}
    t = time.perf_counter()
    device = next(model.parameters()).device
    use_bf16 = bf16 and device.type == "cpu"
    x = (
        torch.from_numpy(preprocess(rgb, depth_m))[None]
        .to(device)
        .contiguous(memory_format=torch.channels_last)
    )
    timings["preprocess"] = time.perf_counter() - t
    with torch.inference_mode(), torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_bf16):
        t = time.perf_counter()
        out = (ghm or model.ghm)(x)
        heat_logits, heads = ghm_numpy(out, 0)
        timings["ghm"] = time.perf_counter() - t

        t = time.perf_counter()
        centres = ghm_centres(heat_logits, heads, depth_m, config.k_center, mc, config, rng)
        centre_m, R0, width_m = lift_centres(centres, depth_m, K)
        cloud = scene_cloud(depth_m, K, mc, rng)
        regions = gather_regions(cloud, centre_m, R0, width_m, mc, rng)
        centres, centre_m, R0, width_m = (
            centres[regions.keep],
            centre_m[regions.keep],
            R0[regions.keep],
            width_m[regions.keep],
        )
        timings["regions"] = time.perf_counter() - t
        if trace is not None:
            trace.heat_logits, trace.centre_m, trace.radius_m = heat_logits, centre_m, width_m
            trace.heat = np.asarray(centres.heat, dtype=np.float64)

        t = time.perf_counter()
        if len(centres) == 0:
            timings["nmg"] = time.perf_counter() - t
            empty = CameraGrasps(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0), np.zeros(0), cloud.points)
            return empty, timings
        logits, offsets = model.local(
            out["features"],
            torch.from_numpy(regions.points).to(device),
            torch.from_numpy(regions.fusion_cells).to(device),
            torch.from_numpy(regions.fusion_point).to(device),
            torch.from_numpy(grasp2d_features(centres, mc)).to(device),
            nmg,
        )
        prob = torch.sigmoid(logits.float()) if mc.multi_label else torch.softmax(logits.float(), dim=1)
        prob, offsets = prob.cpu().numpy(), offsets.float().cpu().numpy()
        timings["nmg"] = time.perf_counter() - t

    t = time.perf_counter()
    grasps = decode_local(centre_m, R0, width_m, centres.heat, prob, offsets, model, config, cloud.points)
    timings["decode"] = time.perf_counter() - t
    return grasps, timings


def decode_local(
    centre_m: np.ndarray,
    R0: np.ndarray,
    width_m: np.ndarray,
    heat: np.ndarray,
    prob: np.ndarray,
    offsets: np.ndarray,
    model: HGGD,
    config: InferenceConfig,
    cloud_camera: np.ndarray,
) -> CameraGrasps:
    """The ``top_anchors`` best anchors of each region as camera-frame grasps, best first."""
    mc = model.config
    gamma, beta = model.nmg.anchors.angles()
    k = min(config.top_anchors, prob.shape[1])
    top = np.argsort(-prob, axis=1)[:, :k]  # (R, k)
    r = np.repeat(np.arange(len(prob)), k)
    a = top.ravel()
    keep = np.abs(gamma[a]) < np.radians(config.max_gamma_deg)
    r, a = r[keep], a[keep]
    R = R0[r] @ anchor_rotations(gamma[a], beta[a])
    c = centre_m[r]
    if config.centre_refine:
        c = c + np.einsum("nij,nj->ni", R0[r], mc.offset_scale_m * np.clip(offsets[r, a], -1.0, 1.0))
    T = np.zeros((len(r), 4, 4))
    T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R, c, 1.0
    score = prob[r, a].astype(np.float64)
    order = np.argsort(-score, kind="stable")
    return CameraGrasps(T[order], width_m[r][order], score[order], heat[r][order], cloud_camera)


# ---------------------------------------------------------------- checkpoints


def save_checkpoint(path: Path, model: HGGD, extra: dict | None = None) -> Path:
    """Write model weights, config and anchors (+ ``extra``, e.g. optimiser state) atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "config": model.config.to_json(),
        "state_dict": model.state_dict(),
    }
    payload.update(extra or {})
    tmp = path.with_name(path.name + TMP_SUFFIX)
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def load_checkpoint(path: Path, device: str = "cpu") -> tuple[HGGD, dict]:
    """The model (eval mode) and the whole checkpoint dict; clear errors for bad files."""
    path = Path(path)
    if not path.is_file():
        raise HggdSimError(f"{path}: no such checkpoint")
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a corrupt file
        raise HggdSimError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise HggdSimError(f"{path}: not an hggd-sim HGGD checkpoint (format field missing or wrong)")
    model = HGGD(ModelConfig.from_json(payload["config"]))
    missing, unexpected = model.load_state_dict(payload["state_dict"], strict=False)
    if missing or unexpected:
        raise HggdSimError(
            f"{path}: weights do not fit the model (missing {missing[:3]}, unexpected {unexpected[:3]})"
        )
    return model.to(device).eval(), payload
