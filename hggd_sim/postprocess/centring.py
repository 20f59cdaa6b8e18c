"""Centring: a grasp near the edge of the observed object is slid along its pads' width
(grasp z) towards the object's middle, where it still passes every check stage.

NMG's centre refinement leaves grasps on curved objects as chords near an edge, where the
contacts are too oblique to hold; this moves them towards the diameter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from hggd_sim.errors import ConfigError
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.postprocess.candidates import Candidates, StageContext
from hggd_sim.postprocess.stage import Stage, StageOutput


@dataclass(frozen=True)
class CentringSettings:
    """Attributes:
    window_m: the points looked at lie within this of the grasp along z, metres.
    max_shift_m: the longest slide, metres.
    min_shift_m: slides shorter than this are not made.
    edge_m: the object ends inside the window when it ends this far short of it.
    min_points: observed points the pads must sweep.
    """

    window_m: float = 0.03
    max_shift_m: float = 0.01
    min_shift_m: float = 0.002
    edge_m: float = 0.003
    min_points: int = 5

    def validate(self) -> None:
        for name in ("window_m", "max_shift_m"):
            if not getattr(self, name) > 0.0:
                raise ConfigError("", name, f"must be > 0, got {getattr(self, name)}")
        if self.min_points < 1:
            raise ConfigError("", "min_points", "must be at least 1")


def centring_shifts(
    T: np.ndarray,
    width: np.ndarray,
    points: np.ndarray,
    tree: cKDTree,
    s: CentringSettings,
    gripper: GripperModel,
) -> np.ndarray:
    """(N,) how far to slide each grasp along its z axis to centre it on the observed object;
    0 where it stays, metres.

    The points looked at are those the closing pads sweep, widened along z: grasp-frame x
    within the pads' length behind the fingertips, |y| within half the jaw width, |z| within
    ``window_m``. Where at least ``min_points`` lie there and the object ends inside the
    window (``edge_m`` short of it) on one side of z only, the slide is to the middle of the
    points' z extent, at most ``max_shift_m``. An object that ends inside the window on both
    sides (a handle) or on neither (a long face) leaves the grasp where it is.

    Args:
        T: (N, 4, 4) world grasps; width: (N,) jaw widths, metres.
        points: (M, 3) the observed cloud (world); tree: its KD-tree.
        gripper: whose pads sweep the points.
    """
    out = np.zeros(len(T))
    if len(T) == 0 or len(points) == 0:
        return out
    width = np.asarray(width, dtype=np.float64)
    tip = gripper.fingertip_x_m(width)
    pad = gripper.pad_size_m[0]
    middle = T[:, :3, 3] + T[:, :3, 0] * (tip - 0.5 * pad)[:, None]
    radius = np.sqrt((0.5 * pad) ** 2 + (0.5 * width) ** 2 + s.window_m**2)
    for i, near in enumerate(tree.query_ball_point(middle, radius)):
        if len(near) < s.min_points:
            continue
        P = (points[near] - T[i, :3, 3]) @ T[i, :3, :3]
        inside = (
            (P[:, 0] <= tip[i])
            & (P[:, 0] >= tip[i] - pad)
            & (np.abs(P[:, 1]) <= 0.5 * width[i])
            & (np.abs(P[:, 2]) <= s.window_m)
        )
        if inside.sum() < s.min_points:
            continue
        lo, hi = P[inside, 2].min(), P[inside, 2].max()
        if (hi < s.window_m - s.edge_m) == (lo > -s.window_m + s.edge_m):
            continue
        shift = float(np.clip(0.5 * (lo + hi), -s.max_shift_m, s.max_shift_m))
        if abs(shift) >= s.min_shift_m:
            out[i] = shift
    return out


class Centring(Stage):
    """Slides each grasp by :func:`centring_shifts` where the slid pose passes every check."""

    name = "centring"
    Settings = CentringSettings

    def apply(self, cands: Candidates, ctx: StageContext) -> StageOutput:
        shift = centring_shifts(cands.T, cands.width_m, ctx.points, ctx.tree, self.settings, ctx.gripper)
        idx = np.flatnonzero(shift)
        T = cands.T.copy()
        if len(idx):
            trial = T[idx].copy()
            trial[:, :3, 3] += shift[idx, None] * trial[:, :3, 2]
            good = ctx.passes(cands[idx].with_(T=trial))
            T[idx[good]] = trial[good]
        return StageOutput(cands.with_(T=T), cands[:0].grasps)

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        """Centring keeps what passed passing: every grasp passes the check stages."""
        return ctx.passes(cands)
