"""Repair: a grasp that fails the pipeline's checks is moved, back along its approach or
sideways along its closing axis, to the nearest pose of a small grid that passes them all.

The stage goes before the checks it repairs for; it removes nothing, and a grasp it cannot
repair is left where it was for the checks after it to remove. A failed grasp that a passing
grasp of a score at least its own would suppress in NMS (the detector's 3 cm / 30 degrees)
is not tried. A move back keeps the contacts on the pads
(:func:`~hggd_sim.detectors.filters.max_back_m`).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain

import numpy as np
from scipy.spatial import cKDTree

from hggd_sim.detectors.filters import max_back_m
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.nms import DETECTOR_NMS, rotation_distance
from hggd_sim.postprocess.candidates import Candidates, StageContext
from hggd_sim.postprocess.stage import Stage, StageOutput


@dataclass(frozen=True)
class RepairSettings:
    """Attributes:
    back_m: longest move back along the approach (grasp -x), metres.
    side_m: longest move either way along the closing axis (grasp y), metres.
    step_m: the grid's step, metres.
    """

    back_m: float = 0.005
    side_m: float = 0.005
    step_m: float = 0.005

    def validate(self) -> None:
        for name in ("back_m", "side_m"):
            if getattr(self, name) < 0.0:
                raise ConfigError("", name, f"must be >= 0, got {getattr(self, name)}")
        if not self.step_m > 0.0:
            raise ConfigError("", "step_m", f"must be > 0, got {self.step_m}")
        if not repair_moves(self.back_m, self.side_m, self.step_m):
            raise ConfigError("", "back_m", "back_m and side_m leave no move shorter than them")


def repair_moves(back_m: float, side_m: float, step_m: float) -> list[tuple[float, float]]:
    """The moves (back, side) of a ``step_m`` grid up to ``back_m`` back and ``side_m`` each
    way, without the null move, nearest first (ties: more back, then +side), metres."""
    backs = np.arange(0.0, back_m + 1e-9, step_m)
    n_side = int(np.floor(side_m / step_m + 1e-9))
    steps = [0, *[k * sign for k in range(1, n_side + 1) for sign in (1, -1)]]
    sides = step_m * np.array(steps, dtype=np.float64)
    moves = [(float(b), float(d)) for b in backs for d in sides if b > 0 or d != 0]
    return sorted(moves, key=lambda m: (round(np.hypot(*m), 9), -m[0], -m[1]))


def not_suppressed(T: np.ndarray, score: np.ndarray, ok: np.ndarray) -> np.ndarray:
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


class Repair(Stage):
    """Moves failing grasps to the nearest grid pose that passes every check stage."""

    name = "repair"
    Settings = RepairSettings

    def apply(self, cands: Candidates, ctx: StageContext) -> StageOutput:
        s = self.settings
        ok = ctx.passes(cands)
        todo = not_suppressed(cands.T, cands.grasps.score, ok)
        if not todo.any():
            return StageOutput(cands, cands[:0].grasps)
        back, side = np.array(repair_moves(s.back_m, s.side_m, s.step_m)).T
        idx = np.flatnonzero(todo)
        allowed = back[None, :] <= max_back_m(cands.contact_m[idx], ctx.limits, ctx.gripper)[:, None] + 1e-9
        g, m = np.nonzero(allowed)  # g ascending, m ascending within each g: nearest first
        T = cands.T[idx[g]].copy()
        T[:, :3, 3] += side[m, None] * T[:, :3, 1] - back[m, None] * T[:, :3, 0]
        trial = cands[idx[g]].with_(T=T)
        good = ctx.passes(trial)
        g, T = g[good], T[good]
        first = np.unique(g, return_index=True)[1]
        T_out, moved = cands.T.copy(), cands.moved.copy()
        T_out[idx[g[first]]] = T[first]
        moved[idx[g[first]]] = True
        return StageOutput(cands.with_(T=T_out, moved=moved), cands[:0].grasps)

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        """Every moved grasp passes the pipeline's check stages (unmoved ones are as given)."""
        ok = np.ones(len(cands), dtype=bool)
        if cands.moved.any():
            ok[cands.moved] = ctx.passes(cands[cands.moved])
        return ok
