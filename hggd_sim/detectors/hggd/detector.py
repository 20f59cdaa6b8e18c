"""The ``hggd`` and ``heatmap-4dof`` policies: a trained checkpoint as a non-privileged detector.

``hggd`` (:class:`HggdDetector`), per observation:

1. :func:`hggd_sim.detectors.hggd.model.predict`: preprocessing, GHM, region aggregation,
   NMG and decoding (camera frame), under bfloat16 autocast on the CPU;
2. to the world frame: these are its raw grasps (predicted jaw widths unclipped), and the
   scene cloud of step 1 (every valid pixel subsampled to 25,600 points) is what the
   pipeline's cloud stages check against (``last_cloud_camera``).

The policy's pipeline (:mod:`hggd_sim.postprocess`) does the rest. ``policies/hggd.toml`` is
the paper's post-processing: the execution filters, HGGD's finger-box check against the
observed cloud, the open gripper's boxes, NMS (3 cm / 30 degrees), the best 50, the jaws
opened 2 cm wider than predicted. ``policies/hggd-tuned.toml`` adds repair moves, finger
clearance, the occlusion band, centring, ``rank_moved_last`` and the opening search, each a
stage of its own.

``heatmap-4dof`` (:class:`Heatmap4DofDetector`) is the planar method HGGD improves on: the
same GHM, no NMG. Each heatmap centre becomes a top-down grasp: approach straight down,
closing axis the image angle theta carried onto the table plane, centre at the observed
point plus the predicted depth shift along the approach, width from the grid head, score
the centre's heat.

Both load the shipped checkpoint (``assets/checkpoints/hggd.pt``) unless ``checkpoint``
names another; the model is loaded once per detector. :meth:`_CheckpointDetector.from_model`
builds either on a model in memory instead (validation during training,
:mod:`~hggd_sim.detectors.hggd.validation`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hggd_sim.detectors.base import StageTimer
from hggd_sim.detectors.hggd.model_config import InferenceConfig
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.paths import CHECKPOINTS_DIR, DATA_ROOT
from hggd_sim.render.observation import Observation

if TYPE_CHECKING:
    from hggd_sim.detectors.hggd.model import HGGD

DEFAULT_CHECKPOINT = CHECKPOINTS_DIR / "hggd.pt"


@dataclass(frozen=True)
class HggdSettings:
    """Settings of the ``hggd`` and ``heatmap-4dof`` detectors.

    Attributes:
        checkpoint: a ``.pt`` from ``hggd-sim train`` ("" = the shipped one); relative paths
            are taken from the project root (:data:`hggd_sim.paths.DATA_ROOT`).
        inference: centre selection and decoding (k_center, ablation switches).
        device: where the network runs, ``"auto"``, ``"cpu"`` or ``"cuda"``
            (:mod:`~hggd_sim.detectors.hggd.compute`).
        precision: ``"auto"``, ``"fp32"`` or ``"bf16"`` (bfloat16 autocast on the CPU);
            ``auto`` takes bf16 only where the CPU runs it natively.
        runtime: NMG's runtime, ``"auto"``, ``"torch"`` or ``"openvino"`` (float32 on the
            CPU only); ``auto`` takes OpenVINO for float32 on the CPU.
        fused_nmg: on the torch runtime, run NMG with its batch norms folded
            (:class:`FusedNMG`; same outputs).
        threads: torch intra-op threads (0 keeps torch's default).
    """

    checkpoint: str = ""
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    device: str = "auto"
    precision: str = "auto"
    runtime: str = "auto"
    fused_nmg: bool = True
    threads: int = 0

    def validate(self) -> None:
        from hggd_sim.detectors.hggd.compute import DEVICES, PRECISIONS, RUNTIMES, check_choice

        self.inference.validate()
        check_choice("device", self.device, DEVICES)
        check_choice("precision", self.precision, PRECISIONS)
        check_choice("runtime", self.runtime, RUNTIMES)
        if self.threads < 0:
            raise ConfigError("", "threads", "must be >= 0")

    def resolved_compute(self) -> dict:
        """What ``device``, ``precision`` and ``runtime`` resolve to on this machine."""
        from hggd_sim.detectors.hggd.compute import resolve

        return resolve(self.device, self.precision, self.runtime).to_dict()

    def checkpoint_path(self) -> Path:
        if not self.checkpoint:
            return DEFAULT_CHECKPOINT
        path = Path(self.checkpoint).expanduser()
        return path if path.is_absolute() else DATA_ROOT / path


class _CheckpointDetector:
    privileged = False
    Settings = HggdSettings

    def __init__(self, settings: HggdSettings | None = None, model: HGGD | None = None) -> None:
        """The detector of ``settings`` on the weights of ``settings.checkpoint``, or of
        ``model`` where given (then the checkpoint is not read; see :meth:`from_model`)."""
        import copy

        import torch

        from hggd_sim.detectors.hggd.compute import resolve
        from hggd_sim.detectors.hggd.model import load_checkpoint
        from hggd_sim.detectors.hggd.nmg import FusedNMG

        self.settings = settings if settings is not None else HggdSettings()
        s = self.settings
        if s.threads:
            torch.set_num_threads(s.threads)
        self.compute = resolve(s.device, s.precision, s.runtime)
        if model is None:
            self.model, _ = load_checkpoint(s.checkpoint_path(), self.compute.device)
        else:  # a copy: the layout change and the compiled runtimes leave the caller's alone
            self.model = copy.deepcopy(model).to(self.compute.device).eval()
        self.model = self.model.to(memory_format=torch.channels_last)
        self.bf16 = self.compute.precision == "bf16"
        #: What runs GHM and NMG: OpenVINO's compiled models, or (None) the torch modules,
        #: NMG with its batch norms folded where ``fused_nmg``.
        self.ghm = self.nmg = None
        if self.compute.runtime == "openvino":
            from hggd_sim.detectors.hggd.ov_runtime import OpenVinoGHM, OpenVinoNMG

            self.ghm = OpenVinoGHM(self.model.ghm, s.threads)
            self.nmg = OpenVinoNMG(self.model.nmg, s.threads)
        elif s.fused_nmg:
            self.nmg = FusedNMG(self.model.nmg)
        self.last_timings: dict[str, float] = {}
        #: (M, 3) the camera-frame scene cloud of the last call, or None (every valid pixel).
        self.last_cloud_camera: np.ndarray | None = None

    @classmethod
    def from_model(cls, model: HGGD, settings: HggdSettings | None = None) -> _CheckpointDetector:
        """The detector of ``settings`` (its ``checkpoint`` ignored) on a snapshot of ``model``:
        the weights as they are now, copied to the settings' device in eval mode, so the
        caller may go on training ``model``."""
        return cls(settings, model=model)

    def detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        """The subclass's ``_detect``, with NumPy's BLAS on one thread (:func:`single_thread_blas`)."""
        from hggd_sim.detectors.hggd.model import single_thread_blas

        with single_thread_blas():
            return self._detect(obs, rng)

    def _raw(self, T: np.ndarray, width: np.ndarray, score: np.ndarray, cloud_camera=None) -> Grasps:
        """The raw grasps of one call (world frame, predicted widths); the cloud they came
        from is kept for the pipeline's cloud stages."""
        self.last_cloud_camera = cloud_camera
        return Grasps(T, np.asarray(width, np.float64), np.asarray(score, np.float64))


class HggdDetector(_CheckpointDetector):
    """HGGD (GHM + NMG) from a trained checkpoint (non-privileged)."""

    name = "hggd"

    def _detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        from hggd_sim.detectors.hggd.model import InferenceTrace, predict

        timer = StageTimer()
        #: The last call's GHM heat map and NMG regions (:mod:`hggd_sim.viz.detector_layers`).
        self.last_inference = InferenceTrace()
        found, stages = predict(
            self.model,
            obs.rgb,
            obs.depth_m,
            obs.K,
            self.settings.inference,
            rng,
            self.bf16,
            self.nmg,
            trace=self.last_inference,
            ghm=self.ghm,
        )
        timer.timings.update(stages)
        T = np.asarray(obs.T_world_camera, dtype=np.float64) @ found.T_camera_grasp
        self.last_timings = timer.timings
        return self._raw(T, found.width_m, found.score, found.cloud_camera)


class Heatmap4DofDetector(_CheckpointDetector):
    """The GHM alone, as top-down planar grasps (non-privileged)."""

    name = "heatmap-4dof"

    def _detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        import torch

        from hggd_sim.detectors.hggd.ghm import preprocess
        from hggd_sim.detectors.hggd.model import flush_denormals, ghm_numpy
        from hggd_sim.detectors.hggd.regions import ghm_centres

        s, timer, mc = self.settings, StageTimer(), self.model.config
        with timer.stage("preprocess"):
            x = (
                torch.from_numpy(preprocess(obs.rgb, obs.depth_m))[None]
                .to(self.compute.device)
                .contiguous(memory_format=torch.channels_last)
            )
        with (
            timer.stage("ghm"),
            flush_denormals(),
            torch.inference_mode(),
            torch.autocast("cpu", torch.bfloat16, enabled=self.bf16),
        ):
            heat_logits, heads = ghm_numpy((self.ghm or self.model.ghm)(x), 0)
        with timer.stage("decode"):
            centres = ghm_centres(heat_logits, heads, obs.depth_m, s.inference.k_center, mc, s.inference, rng)
            T = top_down_grasps(centres, obs)
            width = centres.width_px * _centre_depth(centres, obs) / obs.K[0, 0]
        self.last_timings = timer.timings
        return self._raw(T, width, centres.heat.astype(np.float64))


def _centre_depth(centres, obs: Observation) -> np.ndarray:
    surface = obs.depth_m[centres.v.astype(int), centres.u.astype(int)].astype(np.float64)
    return surface + centres.depth_shift_m


def top_down_grasps(centres, obs: Observation) -> np.ndarray:
    """(M, 4, 4) world grasps: approach -z, closing along theta carried to the table plane."""
    from hggd_sim.detectors.hggd.regions import lift_centres

    centre_m, R0, _ = lift_centres(centres, obs.depth_m, obs.K)
    T_wc = np.asarray(obs.T_world_camera, dtype=np.float64)
    surface = T_wc[:3, :3] @ (centre_m - R0[:, :, 0] * centres.depth_shift_m[:, None]).T + T_wc[:3, 3:4]
    closing = (T_wc[:3, :3] @ R0[:, :, 1].T).T
    closing[:, 2] = 0.0
    norm = np.linalg.norm(closing, axis=1, keepdims=True)
    closing = np.where(norm > 1e-9, closing / np.maximum(norm, 1e-12), [1.0, 0.0, 0.0])
    x = np.tile([0.0, 0.0, -1.0], (len(centres), 1))
    z = np.cross(x, closing)
    T = np.zeros((len(centres), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, 3, 3] = x, closing, z, 1.0
    T[:, :3, 3] = surface.T + x * np.abs(centres.depth_shift_m)[:, None]
    return T
