"""Ranking stages: moved grasps after unmoved ones, grasp NMS, the best k."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hggd_sim.errors import ConfigError
from hggd_sim.grasp.nms import DETECTOR_NMS, NmsThresholds, nms_indices, rotation_distance
from hggd_sim.postprocess.candidates import Candidates, StageContext
from hggd_sim.postprocess.stage import Stage, StageOutput, split


class RankMovedLast(Stage):
    """Scores in [0, 1]: 0.5 + score / 2 for grasps where the detector put them, score / 2 for
    those a repair moved, so every moved grasp ranks (and meets NMS) after every unmoved one
    and each group keeps its order. A moved grasp is a guess 5 mm off the detector's."""

    name = "rank_moved_last"

    def apply(self, cands: Candidates, ctx: StageContext) -> StageOutput:
        return StageOutput(
            cands.with_(score=rank_moved_last(cands.grasps.score, cands.moved)), cands[:0].grasps
        )

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        """Each moved grasp scores no higher than any unmoved one."""
        score, moved = cands.grasps.score, cands.moved
        floor = score[~moved].min(initial=np.inf)
        return ~moved | (score <= floor)


def rank_moved_last(score: np.ndarray, moved: np.ndarray) -> np.ndarray:
    """(N,) rank scores, see :class:`RankMovedLast`."""
    score = np.clip(np.asarray(score, dtype=np.float64), 0.0, 1.0)
    return np.where(np.asarray(moved, dtype=bool), 0.5 * score, 0.5 + 0.5 * score)


@dataclass(frozen=True)
class NmsSettings:
    """Attributes: translation_m (metres) and rotation_deg (degrees), both strict (<)."""

    translation_m: float = DETECTOR_NMS.translation_m
    rotation_deg: float = float(np.degrees(DETECTOR_NMS.rotation_rad))

    def validate(self) -> None:
        if self.translation_m < 0.0:
            raise ConfigError("", "translation_m", f"must be >= 0, got {self.translation_m}")
        if not 0.0 <= self.rotation_deg <= 180.0:
            raise ConfigError("", "rotation_deg", f"must be in [0, 180], got {self.rotation_deg}")

    @property
    def thresholds(self) -> NmsThresholds:
        # The detector's own thresholds exactly, where they are the settings.
        if (self.translation_m, self.rotation_deg) == (NmsSettings.translation_m, NmsSettings.rotation_deg):
            return DETECTOR_NMS
        return NmsThresholds(self.translation_m, float(np.radians(self.rotation_deg)))


class Nms(Stage):
    """Grasp NMS, best score first (:func:`~hggd_sim.grasp.nms.nms_indices`); the result is ranked."""

    name = "nms"
    Settings = NmsSettings

    def apply(self, cands: Candidates, ctx: StageContext) -> StageOutput:
        order = np.argsort(-cands.grasps.score, kind="stable")
        ranked = cands[order]
        keep = np.zeros(len(ranked), dtype=bool)
        keep[nms_indices(ranked.T, ranked.grasps.score, self.settings.thresholds)] = True
        return split(ranked, keep)

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        """No grasp has a better-ranked duplicate (within both thresholds) before it."""
        t = self.settings.thresholds
        ok = np.ones(len(cands), dtype=bool)
        T = cands.T
        for i in range(1, len(cands)):
            near = np.linalg.norm(T[:i, :3, 3] - T[i, :3, 3], axis=1) < t.translation_m
            if near.any():
                ok[i] = not (rotation_distance(T[i, :3, :3], T[:i][near, :3, :3]) < t.rotation_rad).any()
        return ok


@dataclass(frozen=True)
class TopKSettings:
    """Attributes: max_grasps, grasps returned at most."""

    max_grasps: int = 50

    def validate(self) -> None:
        if self.max_grasps < 1:
            raise ConfigError("", "max_grasps", f"must be at least 1, got {self.max_grasps}")


class TopK(Stage):
    """The ``max_grasps`` best-scored grasps, ranked."""

    name = "top_k"
    Settings = TopKSettings

    def apply(self, cands: Candidates, ctx: StageContext) -> StageOutput:
        ranked = cands[np.argsort(-cands.grasps.score, kind="stable")]
        keep = np.arange(len(ranked)) < self.settings.max_grasps
        return split(ranked, keep)

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        """The first ``max_grasps`` only."""
        return np.arange(len(cands)) < self.settings.max_grasps
