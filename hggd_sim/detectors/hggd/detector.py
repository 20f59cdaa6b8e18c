"""The ``hggd`` and ``heatmap-4dof`` policies: a trained checkpoint as a non-privileged detector.

``hggd`` (:class:`HggdDetector`), per observation:

1. :func:`hggd_sim.detectors.hggd.model.predict`: preprocessing, GHM, region aggregation,
   NMG and decoding (camera frame), under bfloat16 autocast on the CPU;
2. ``filter``: to the world frame; widths clipped to the 2F-85's 85 mm; the execution
   filters every geometric baseline uses (:mod:`hggd_sim.detectors.filters`: approach cone,
   workspace, fingertips above the table while closing, moved back along the approach
   where needed, no gripper box under the table);
3. ``collision``: HGGD's check against the observed cloud (the scene cloud of step 1,
   every valid pixel subsampled to 25,600 points, cropped to the workspace and voxelised):
   the 2F-85-sized finger boxes and the approach corridor must hold no point,
   and at least ``min_points_between`` points must lie between the jaws; and, as the
   gripper approaches fully open, no point inside its exact open boxes (as ``antipodal``);
   optionally, two stricter checks on the fingers (pads and follower links): no observed
   point within ``finger_clearance_m`` of them, and (``occlusion_band_m``) none of them in
   the unseen space just behind the observed surface, which counts as occupied. Optionally
   (``repair_back_m``, ``repair_side_m``), a grasp that fails any of these checks is
   moved, back along its approach or sideways along its closing axis in 5 mm steps,
   nearest move first, to the first pose that passes them all
   (:meth:`_CheckpointDetector._repair`; a failed grasp that a passing one of a higher score
   would suppress in NMS is not tried), and (``rank_moved_last``) ranked after every grasp
   that passed unmoved. A grasp that still fails is dropped. Optionally
   (``centre_window_m``), each passing grasp is then slid along its pads' width to the middle
   of the observed object where the object ends beside it (:func:`centring_shifts`), if it
   still passes every check there. If the finger
   checks leave no grasp, the grasps that passed the others are kept instead
   (``fallback_to_unchecked``);
4. ``nms``: grasp NMS (3 cm / 30 degrees), ranked by the NMG score (or, with
   ``rank_moved_last``, the unmoved grasps first), the best ``max_grasps``;
   with the finger checks on, each kept grasp then opens from its predicted width plus
   ``width_margin_m`` in 1 cm steps until its fingers pass them
   (:meth:`_CheckpointDetector._choose_opening`, timed under ``collision``).

The ``hggd`` policy (``policies/hggd.toml``) turns the finger checks, the moves, their
ranking and the centring on; ``hggd-paper`` is the network with the paper's post-processing only.

``heatmap-4dof`` (:class:`Heatmap4DofDetector`) is the planar method HGGD improves on: the
same GHM, no NMG. Each heatmap centre becomes a top-down grasp: approach straight down,
closing axis the image angle theta carried onto the table plane, centre at the observed
point plus the predicted depth shift along the approach, width from the grid head, score
the centre's heat.

Both load the shipped checkpoint (``assets/checkpoints/hggd.pt``) unless ``checkpoint``
names another; the model is loaded once per detector.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from hggd_sim.detectors.base import StageTimer
from hggd_sim.detectors.cloud import CloudSettings, crop_to_workspace, cropped_world_points, voxel_downsample
from hggd_sim.detectors.filters import (
    ExecutionLimits,
    execution_mask,
    lift_to_clear_table,
    max_back_m,
    table_free,
    table_height_m,
)
from hggd_sim.detectors.gripper_cloud import FINGER_BOXES, gripper_box_point_counts, occluded_finger_points
from hggd_sim.detectors.hggd.config import InferenceConfig
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.antipodal import AntipodalConfig
from hggd_sim.grasp.collision import FingerBoxSpec, point_cloud_collisions
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import MAX_WIDTH_M, PAD_SIZE_M, fingertip_x_m
from hggd_sim.grasp.nms import DETECTOR_NMS, grasp_nms, rotation_distance
from hggd_sim.paths import ASSETS_DIR
from hggd_sim.render.observation import Observation

OPENING_STEP_M = 0.01
#: The grid of moves tried by :meth:`_CheckpointDetector._repair`.
REPAIR_STEP_M = 0.005
#: :func:`centring_shifts`: the least slide worth making, how far inside the window an object
#: must end to count as ending there, and the observed points the pads must hold.
CENTRE_MIN_SHIFT_M = 0.002
CENTRE_EDGE_M = 0.003
CENTRE_MIN_POINTS = 5
DEFAULT_CHECKPOINT = ASSETS_DIR / "checkpoints" / "hggd.pt"
MIN_WIDTH_M = 0.005
#: The labels' jaw width is the contact distance plus this (AntipodalConfig.width_margin_m).
LABEL_WIDTH_MARGIN_M = AntipodalConfig().width_margin_m


@dataclass(frozen=True)
class HggdSettings:
    """Settings of the ``hggd`` and ``heatmap-4dof`` detectors.

    Attributes:
        checkpoint: a ``.pt`` from ``hggd-sim train`` ("" = the shipped one); relative paths
            are taken from the repository root.
        inference: centre selection and decoding (k_center, ablation switches).
        cloud: the collision cloud's crop and voxel (5 mm).
        limits: the execution filters.
        min_points_between: cloud points required between the jaws (HGGD: more than 2).
        occlusion_band_m: if positive, the space this deep behind the observed surface
            counts as occupied (:func:`occluded_finger_points`): a grasp whose fingers are
            in it fully open is dropped, the others open (1 cm steps, up to 85 mm) until
            their fingers leave it. Off by default.
        finger_clearance_m: if positive, no observed point may lie within this of a finger
            box (pads and follower links), fully open or at the returned opening; the
            opening is chosen as for ``occlusion_band_m``, and with it. Off by default;
            ``policies/hggd.toml`` and ``policies/hggd-clear.toml`` set both (README).
        repair_back_m: if positive, a grasp that fails the cloud checks (HGGD's, the open
            gripper's and the finger checks above) is moved back along its approach by up to
            this, in 5 mm steps, and kept at the first pose that passes them all (as long as
            its contacts stay on the pads); with ``repair_side_m``, the moves are tried
            nearest first (:func:`repair_moves`). Off by default.
        repair_side_m: as ``repair_back_m``, sideways along the closing axis (both ways).
        fallback_to_unchecked: when ``occlusion_band_m`` and ``finger_clearance_m`` leave
            no grasp, return the grasps that passed the other checks (at their opening of
            predicted width + ``width_margin_m``) rather than none, so that an episode does
            not end for want of a grasp. Off by default (runs made before it existed had it
            off); ``policies/hggd.toml`` and ``policies/hggd-clear.toml`` turn it on.
        centre_window_m: if positive, every grasp that passed the cloud checks is slid along
            its z axis (the width of the pads) towards the middle of the observed points
            between the pads within this of it, where the object ends inside that window on
            one side only, by at most ``centre_max_shift_m``; the slid grasp is kept only if
            it passes every cloud check (:func:`centring_shifts`). NMG's centre refinement
            leaves grasps on curved novel objects as chords near an edge, where the contacts
            are too oblique to hold; this moves them towards the diameter. Off by default;
            ``policies/hggd.toml`` sets 3 cm.
        centre_max_shift_m: the longest slide of ``centre_window_m``.
        rank_moved_last: rank every grasp that passed the cloud checks only after a repair
            move below every grasp that passed where the network put it (within each group,
            by the NMG score; :func:`rank_moved_last`). The returned score is then that rank
            score. Off by default; ``policies/hggd.toml`` turns it on.
        width_margin_m: added to each returned width (at most 85 mm) after the checks, which
            use the predicted width (see :meth:`_finish`).
        max_grasps: grasps returned at most.
        bf16: bfloat16 autocast on the CPU (float32 if false).
        fused_nmg: run NMG with its batch norms folded (:class:`FusedNMG`; same outputs).
        threads: torch intra-op threads (0 keeps torch's default).
    """

    checkpoint: str = ""
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    cloud: CloudSettings = field(default_factory=lambda: CloudSettings(voxel_m=0.005))
    limits: ExecutionLimits = field(default_factory=ExecutionLimits)
    min_points_between: int = 3
    occlusion_band_m: float = 0.0
    finger_clearance_m: float = 0.0
    repair_back_m: float = 0.0
    repair_side_m: float = 0.0
    fallback_to_unchecked: bool = False
    rank_moved_last: bool = False
    centre_window_m: float = 0.0
    centre_max_shift_m: float = 0.01
    width_margin_m: float = 0.02
    max_grasps: int = 50
    bf16: bool = True
    fused_nmg: bool = True
    threads: int = 0

    def validate(self) -> None:
        self.inference.validate()
        if self.max_grasps < 1:
            raise ConfigError("", "max_grasps", "must be at least 1")
        if self.threads < 0:
            raise ConfigError("", "threads", "must be >= 0")
        for name in (
            "occlusion_band_m",
            "finger_clearance_m",
            "repair_back_m",
            "repair_side_m",
            "centre_window_m",
            "centre_max_shift_m",
        ):
            if getattr(self, name) < 0:
                raise ConfigError("", name, f"must be >= 0, got {getattr(self, name)}")

    def checkpoint_path(self) -> Path:
        from hggd_sim.paths import REPO_ROOT

        if not self.checkpoint:
            return DEFAULT_CHECKPOINT
        path = Path(self.checkpoint).expanduser()
        return path if path.is_absolute() else REPO_ROOT / path


class _CheckpointDetector:
    privileged = False
    Settings = HggdSettings

    def __init__(self, settings: HggdSettings | None = None) -> None:
        import torch

        from hggd_sim.detectors.hggd.model import load_checkpoint

        self.settings = settings if settings is not None else HggdSettings()
        if self.settings.threads:
            torch.set_num_threads(self.settings.threads)
        self.model, _ = load_checkpoint(self.settings.checkpoint_path())
        self.model = self.model.to(memory_format=torch.channels_last)
        from hggd_sim.detectors.hggd.nmg import FusedNMG

        self.fused_nmg = FusedNMG(self.model.nmg) if self.settings.fused_nmg else None
        self.last_timings: dict[str, float] = {}
        #: The network's grasps of the last call before the filters, checks and NMS (world
        #: frame, predicted jaw widths unclipped), for diagnosis (:mod:`hggd_sim.protocol.diagnose`).
        self.last_candidates: Grasps = Grasps.empty()

    def detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        """The subclass's ``_detect``, with NumPy's BLAS on one thread (:func:`single_thread_blas`)."""
        from hggd_sim.detectors.hggd.model import single_thread_blas

        with single_thread_blas():
            return self._detect(obs, rng)

    def _finish(
        self,
        obs: Observation,
        T: np.ndarray,
        width: np.ndarray,
        score: np.ndarray,
        timer: StageTimer,
        cloud_camera: np.ndarray | None = None,
    ) -> Grasps:
        """Filters, the cloud collision check (on ``cloud_camera`` if given, else on every
        valid pixel) and NMS."""
        s = self.settings
        self.last_candidates = Grasps(T, np.asarray(width, np.float64), np.asarray(score, np.float64))
        with timer.stage("filter"):
            contact = np.maximum(width - LABEL_WIDTH_MARGIN_M, MIN_WIDTH_M)
            width = np.clip(width, MIN_WIDTH_M, MAX_WIDTH_M)
            keep = execution_mask(T, s.limits)
            T, width, score, contact = T[keep], width[keep], score[keep], contact[keep]
            # Grasps on low objects close with their fingertips at or under the table: move
            # them back along the approach as far as the contacts stay on the pads. The
            # contact width is the predicted jaw width less the labels' margin.
            T, clear = lift_to_clear_table(T, contact, s.limits)
            clear[clear] = table_free(T[clear], width[clear], s.limits)
            T, width, score = T[clear], width[clear], score[clear]
        with timer.stage("collision"):
            if cloud_camera is None:
                world = cropped_world_points(obs, s.cloud, s.limits)
            else:
                world = crop_to_workspace(cloud_camera, obs.T_world_camera, s.cloud, s.limits)
            points = voxel_downsample(world, s.cloud.voxel_m)
            tree = cKDTree(points)
            passed = self._cloud_clear(obs, T, width, points, tree)
            moved, ok = self._repair(obs, T, width, score, passed, points, tree)
            if s.centre_window_m > 0:
                moved = self._centre(obs, moved, width, ok, points, tree)
            if s.rank_moved_last:
                score = rank_moved_last(score, ok & ~passed)
            # The checks above used the predicted width: a grasp whose fingers would touch the
            # observed object at that width is mis-centred and is rejected. The jaws are then
            # asked to open wider than predicted, so that width errors do not put a finger
            # into the object.
            opening = np.clip(width + s.width_margin_m, MIN_WIDTH_M, MAX_WIDTH_M)
            choose = self._strict
            if self._strict and not ok.any() and s.fallback_to_unchecked:
                # When the finger checks leave nothing, the grasps that passed the checks
                # before them are returned instead (if asked): an episode does not end for
                # want of a grasp that the stricter checks would only have preferred to avoid.
                checked = self._cloud_clear(obs, T, width, points, tree, fingers=False)
                T, opening, score, choose = T[checked], opening[checked], score[checked], False
            else:
                T, opening, score = moved[ok], opening[ok], score[ok]
        with timer.stage("nms"):
            result = grasp_nms(Grasps(T, opening, score).sorted(), DETECTOR_NMS)[: s.max_grasps]
        if choose and len(result):
            # The fingers' opening, chosen for the grasps NMS keeps (NMS does not look at it).
            with timer.stage("collision"):
                T = result.T_world_grasp
                result = Grasps(T, self._choose_opening(obs, T, result.width_m, points, tree), result.score)
        return result

    @property
    def _strict(self) -> bool:
        return self.settings.occlusion_band_m > 0 or self.settings.finger_clearance_m > 0

    def _cloud_clear(
        self, obs, T, width, points, tree, fingers: bool = True, hggd: bool = True
    ) -> np.ndarray:
        """(N,) bool: (``hggd``) HGGD's finger-box check at ``width`` passes (no point in the
        boxes and corridor, ``min_points_between`` between the jaws), no observed point is in
        the open gripper's boxes, and (``fingers``) the fingers are clear fully open
        (:meth:`_fingers_clear`, where its settings are on)."""
        s = self.settings
        ok = np.ones(len(T), dtype=bool)
        if hggd:
            found = point_cloud_collisions(T, width, points, FingerBoxSpec.for_2f85())
            ok = found.accepted(s.min_points_between)
        # The finger checks reject more of the moved grasps than the open boxes do: first.
        if fingers and self._strict and ok.any():
            ok[ok] = self._fingers_clear(obs, T[ok], MAX_WIDTH_M, points, tree)
        if ok.any():
            ok[ok] = gripper_box_point_counts(T[ok], MAX_WIDTH_M, points, tree) == 0
        return ok

    def _executable_and_clear(self, obs, T, width, points, tree, hggd: bool = True) -> np.ndarray:
        """(N,) bool: the moved or slid grasps ``T`` pass the execution filters and the
        cloud checks (:meth:`_cloud_clear`, ``hggd`` as there) at ``width``."""
        ok = execution_mask(T, self.settings.limits)
        if ok.any():
            ok[ok] = self._cloud_clear(obs, T[ok], width[ok], points, tree, hggd=hggd)
        return ok

    def _repair(self, obs, T, width, score, ok, points, tree):
        """Grasps that failed the cloud checks (``~ok``), moved to the nearest pose of
        :func:`repair_moves` that passes the execution filters and every cloud check
        (:meth:`_cloud_clear`); a move back keeps the contacts on the pads
        (:func:`~hggd_sim.detectors.filters.max_back_m`, as in ``lift_to_clear_table``). A failed grasp near a
        passing one of a higher score (within the NMS thresholds, which it would not
        survive) is not tried.

        Returns:
            T: (N, 4, 4) the grasps, the repaired ones moved (a copy).
            ok: (N,) bool, the grasp passes (as it was, or moved).
        """
        s = self.settings
        T, ok = np.array(T, dtype=np.float64, copy=True), np.array(ok, dtype=bool, copy=True)
        moves = repair_moves(s.repair_back_m, s.repair_side_m)
        todo = _not_suppressed(T, score, ok) if moves else np.zeros(len(T), dtype=bool)
        if not todo.any():
            return T, ok
        contact = np.maximum(width - LABEL_WIDTH_MARGIN_M, MIN_WIDTH_M)
        max_back = max_back_m(contact, s.limits)
        idx = np.flatnonzero(todo)
        back, side = np.array(moves).T
        # HGGD's check for every move of every grasp at once (grasp frame: x = -back, y = side).
        allowed = point_cloud_collisions(
            T[idx], width[idx], points, FingerBoxSpec.for_2f85(), shifts_m=np.stack([-back, side], axis=1)
        ).accepted(s.min_points_between)
        allowed &= back[None, :] <= max_back[idx, None] + 1e-9
        rise = side[None, :] * T[idx, 2, 1, None] - back[None, :] * T[idx, 2, 0, None]
        allowed &= table_height_m(T[idx], width[idx], s.limits)[:, None] + rise > 0.0
        g, m = np.nonzero(allowed)  # g ascending, m ascending within each g: nearest first
        trial = T[idx[g]].copy()
        trial[:, :3, 3] += side[m, None] * trial[:, :3, 1] - back[m, None] * trial[:, :3, 0]
        good = self._executable_and_clear(obs, trial, width[idx[g]], points, tree, hggd=False)
        g, trial = g[good], trial[good]
        first = np.unique(g, return_index=True)[1]
        T[idx[g[first]]] = trial[first]
        ok[idx[g[first]]] = True
        return T, ok

    def _centre(self, obs, T, width, ok, points, tree) -> np.ndarray:
        """``T`` with each passing grasp (``ok``) slid by :func:`centring_shifts` where the
        slid pose passes the execution filters and every cloud check (a copy)."""
        s = self.settings
        T = np.array(T, dtype=np.float64, copy=True)
        idx = np.flatnonzero(ok)
        shift = centring_shifts(T[idx], width[idx], points, tree, s.centre_window_m, s.centre_max_shift_m)
        idx, shift = idx[shift != 0], shift[shift != 0]
        if len(idx) == 0:
            return T
        trial = T[idx].copy()
        trial[:, :3, 3] += shift[:, None] * trial[:, :3, 2]
        good = self._executable_and_clear(obs, trial, width[idx], points, tree)
        T[idx[good]] = trial[good]
        return T

    def _choose_opening(self, obs, T, opening, points, tree) -> np.ndarray:
        """(N,) the narrowest opening, from ``opening`` up in steps of ``OPENING_STEP_M``,
        whose fingers are clear (:meth:`_fingers_clear`); the full 85 mm where none is (the
        grasps were checked clear fully open)."""
        chosen = np.full(len(T), MAX_WIDTH_M)
        todo = np.arange(len(T))
        for extra in np.arange(0.0, MAX_WIDTH_M, OPENING_STEP_M):
            trial = opening[todo] + extra
            todo = todo[trial < MAX_WIDTH_M]
            trial = trial[trial < MAX_WIDTH_M]
            if len(todo) == 0:
                break
            clear = self._fingers_clear(obs, T[todo], trial, points, tree)
            chosen[todo[clear]] = trial[clear]
            todo = todo[~clear]
        return chosen

    def _fingers_clear(self, obs, T, opening, points, tree) -> np.ndarray:
        """(N,) bool: at ``opening`` ((N,) or one for all), no observed point within
        ``finger_clearance_m`` of a finger box, and no finger point in the occluded band
        behind the observed surface (:func:`occluded_finger_points`); each check only where
        its setting is positive."""
        s = self.settings
        clear = np.ones(len(T), dtype=bool)
        opening = np.asarray(opening, dtype=np.float64)
        if s.finger_clearance_m > 0 and len(T):
            clear = gripper_box_point_counts(
                T, opening, points, tree, names=FINGER_BOXES, inflate_m=s.finger_clearance_m
            ) == 0
        if s.occlusion_band_m > 0 and clear.any():
            clear[clear] = occluded_finger_points(
                T[clear],
                opening if opening.ndim == 0 else opening[clear],
                obs.depth_m,
                obs.K,
                obs.T_world_camera,
                s.occlusion_band_m,
                table_top_z=s.limits.table_top_z,
            ) == 0
        return clear


class HggdDetector(_CheckpointDetector):
    """HGGD (GHM + NMG) from a trained checkpoint (non-privileged)."""

    name = "hggd"

    def _detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        from hggd_sim.detectors.hggd.model import predict

        timer = StageTimer()
        found, stages = predict(
            self.model,
            obs.rgb,
            obs.depth_m,
            obs.K,
            self.settings.inference,
            rng,
            self.settings.bf16,
            self.fused_nmg,
        )
        timer.timings.update(stages)
        T = np.asarray(obs.T_world_camera, dtype=np.float64) @ found.T_camera_grasp
        result = self._finish(obs, T, found.width_m, found.score, timer, found.cloud_camera)
        self.last_timings = timer.timings
        return result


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
            x = torch.from_numpy(preprocess(obs.rgb, obs.depth_m))[None].contiguous(
                memory_format=torch.channels_last
            )
        with (
            timer.stage("ghm"),
            flush_denormals(),
            torch.inference_mode(),
            torch.autocast("cpu", torch.bfloat16, enabled=s.bf16),
        ):
            heat_logits, heads = ghm_numpy(self.model.ghm(x), 0)
        with timer.stage("decode"):
            centres = ghm_centres(heat_logits, heads, obs.depth_m, s.inference.k_center, mc, s.inference, rng)
            T = top_down_grasps(centres, obs)
            width = centres.width_px * _centre_depth(centres, obs) / obs.K[0, 0]
        result = self._finish(obs, T, width, centres.heat.astype(np.float64), timer)
        self.last_timings = timer.timings
        return result


def _not_suppressed(T: np.ndarray, score: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(N,) bool: the failed grasps (``~ok``) with no passing grasp of a score at least
    theirs within the detector's NMS thresholds."""
    out = ~np.asarray(ok, dtype=bool)
    good = np.flatnonzero(ok)
    if len(good) == 0 or not out.any():
        return out
    failed = np.flatnonzero(out)
    near = cKDTree(T[good, :3, 3]).query_ball_point(T[failed, :3, 3], DETECTOR_NMS.translation_m)
    sizes = np.fromiter(map(len, near), dtype=np.int64, count=len(near))
    f = np.repeat(failed, sizes)  # (failed, passing) pairs within the translation threshold
    g = good[np.fromiter(chain.from_iterable(near), dtype=np.int64, count=int(sizes.sum()))]
    pair = score[g] >= score[f]
    f, g = f[pair], g[pair]
    close = rotation_distance(T[f, :3, :3], T[g, :3, :3]) < DETECTOR_NMS.rotation_rad
    out[f[close]] = False
    return out


def rank_moved_last(score: np.ndarray, moved: np.ndarray) -> np.ndarray:
    """(N,) rank scores in [0, 1]: 0.5 + score / 2 for grasps kept where the network put
    them, score / 2 for the moved ones, so that every moved grasp ranks (and meets NMS) after
    every unmoved one, and each group keeps the NMG order. A moved grasp is a guess 5 mm off
    the network's; the network's own pose, where it passes, is the better grasp."""
    score = np.clip(np.asarray(score, dtype=np.float64), 0.0, 1.0)
    return np.where(np.asarray(moved, dtype=bool), 0.5 * score, 0.5 + 0.5 * score)


def centring_shifts(
    T: np.ndarray, width: np.ndarray, points: np.ndarray, tree: cKDTree, window_m: float, max_shift_m: float
) -> np.ndarray:
    """(N,) how far to slide each grasp along its z axis (the width of the pads) to centre it
    on the observed object; 0 where it stays.

    The points looked at are those the closing pads sweep, widened along z: grasp-frame x
    within the pads' length behind the fingertips, |y| within half the jaw width ``width``,
    |z| within ``window_m``. Where at least ``CENTRE_MIN_POINTS`` lie there and the object
    ends inside the window (``CENTRE_EDGE_M`` short of it) on one side of z only, the grasp
    is near that edge and the slide is to the middle of the points' z extent, at most
    ``max_shift_m``; slides under ``CENTRE_MIN_SHIFT_M`` are not made. An object that ends
    inside the window on both sides (a handle, a thin part) or on neither (a long face) leaves
    the grasp where it is.

    Args:
        T: (N, 4, 4) world grasps; width: (N,) jaw widths, metres.
        points: (M, 3) the observed cloud (world); tree: its KD-tree.
    """
    out = np.zeros(len(T))
    if len(T) == 0 or window_m <= 0:
        return out
    width = np.asarray(width, dtype=np.float64)
    tip = fingertip_x_m(width)
    pad = PAD_SIZE_M[0]
    middle = T[:, :3, 3] + T[:, :3, 0] * (tip - 0.5 * pad)[:, None]
    radius = np.sqrt((0.5 * pad) ** 2 + (0.5 * width) ** 2 + window_m**2)
    for i, near in enumerate(tree.query_ball_point(middle, radius)):
        if len(near) < CENTRE_MIN_POINTS:
            continue
        P = (points[near] - T[i, :3, 3]) @ T[i, :3, :3]
        inside = (
            (P[:, 0] <= tip[i])
            & (P[:, 0] >= tip[i] - pad)
            & (np.abs(P[:, 1]) <= 0.5 * width[i])
            & (np.abs(P[:, 2]) <= window_m)
        )
        if inside.sum() < CENTRE_MIN_POINTS:
            continue
        lo, hi = P[inside, 2].min(), P[inside, 2].max()
        if (hi < window_m - CENTRE_EDGE_M) == (lo > -window_m + CENTRE_EDGE_M):
            continue
        shift = float(np.clip(0.5 * (lo + hi), -max_shift_m, max_shift_m))
        if abs(shift) >= CENTRE_MIN_SHIFT_M:
            out[i] = shift
    return out


def repair_moves(back_m: float, side_m: float, step_m: float = REPAIR_STEP_M) -> list[tuple[float, float]]:
    """The moves (back along the approach, sideways along the closing axis) of
    :meth:`_CheckpointDetector._repair`: a ``step_m`` grid up to ``back_m`` back and
    ``side_m`` each way, without the null move, nearest first (ties: more back, then +side)."""
    backs = np.arange(0.0, back_m + 1e-9, step_m)
    n_side = int(np.floor(side_m / step_m + 1e-9))
    steps = [0, *[k * sign for k in range(1, n_side + 1) for sign in (1, -1)]]
    sides = step_m * np.array(steps, dtype=np.float64)
    moves = [(float(b), float(d)) for b in backs for d in sides if b > 0 or d != 0]
    return sorted(moves, key=lambda m: (round(np.hypot(*m), 9), -m[0], -m[1]))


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
