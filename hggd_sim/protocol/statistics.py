"""Episode-level intervals of a run's rates, and paired differences between two runs.

The attempts of one episode share a scene and the detector's view of it, so they are not
independent trials; the episodes are (each has its own seed). Every interval here is a
cluster bootstrap over episodes: whole episodes are drawn with replacement, the pooled rate
(a ratio of sums over the drawn episodes, as in :mod:`hggd_sim.protocol.metrics`) is
recomputed on each resample, and the interval is the percentile interval of the resampled
rates (the 2.5th and 97.5th percentiles at the 95 % level).

Why percentile and not BCa: BCa's bias correction is undefined when no resample falls below
the estimate (a cell with every episode cleared, common on the packed task), and its
jackknife acceleration is noisy with few episodes; the pooled rates over tens of episodes
have nearly symmetric bootstrap distributions, where BCa moves the ends little. Percentile
intervals also stay inside [0, 1]. Their coverage on clustered data is checked in
``tests/test_protocol_statistics.py``.

A rate that is the same in every episode (every episode cleared) gets a zero-width interval:
it says only that no episode differed. A rate with no defined resample (no executed attempt),
or of fewer than :data:`MIN_EPISODES` episodes (one episode says nothing about how episodes
vary), gets the uninformative interval (0, 1), as
:func:`~hggd_sim.protocol.metrics.wilson_interval` does for n = 0; a difference (-1, 1).

Resampling is seeded: the same rows and :class:`BootstrapSettings` give the same intervals.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.records import AttemptRecord, EpisodeRecord

#: The interval method, as recorded in summary.json.
METHOD = "episode_bootstrap_percentile"
#: Fewest episodes an interval is estimated from; fewer give the uninformative interval.
MIN_EPISODES = 2
#: Half-width in rate units (2 percentage points) that :func:`episodes_for_half_width` aims at.
TARGET_HALF_WIDTH = 0.02


@dataclass(frozen=True)
class BootstrapSettings:
    """How intervals are resampled.

    Attributes:
        resamples: bootstrap resamples of the episodes (at least 100).
        seed: seed of the resampling generator, ``np.random.default_rng(seed)``.
        level: coverage of the interval, in (0, 1).
    """

    resamples: int = 2000
    seed: int = 0
    level: float = 0.95

    def __post_init__(self) -> None:
        if isinstance(self.resamples, bool) or not isinstance(self.resamples, int) or self.resamples < 100:
            raise ValueError(f"bootstrap resamples must be an int >= 100, got {self.resamples!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"bootstrap seed must be a non-negative int, got {self.seed!r}")
        if not 0.0 < float(self.level) < 1.0:
            raise ValueError(f"bootstrap level must lie in (0, 1), got {self.level!r}")

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)

    def to_dict(self) -> dict[str, Any]:
        return {"method": METHOD, "resamples": self.resamples, "seed": self.seed, "level": self.level}


@dataclass(frozen=True)
class EpisodeCounts:
    """A run's counts per finished episode, sorted by episode index; every array is (E,).

    Attributes:
        episode: episode indices (int64).
        episode_seed: the episodes' seeds (uint64).
        successes: successful attempts.
        executed: executed attempts (the success rate's denominator).
        cleared: 1 where the episode was fully cleared, else 0.
        removed: objects removed by grasping.
        objects: objects in the scene.
    """

    episode: np.ndarray
    episode_seed: np.ndarray
    successes: np.ndarray
    executed: np.ndarray
    cleared: np.ndarray
    removed: np.ndarray
    objects: np.ndarray

    def __len__(self) -> int:
        return len(self.episode)

    @staticmethod
    def from_records(attempts: Sequence[AttemptRecord], episodes: Sequence[EpisodeRecord]) -> EpisodeCounts:
        """Counts of finished episodes; attempt rows of other episodes are ignored."""
        rows = sorted(episodes, key=lambda e: e.episode)
        where = {e.episode: i for i, e in enumerate(rows)}
        successes = np.zeros(len(rows), dtype=np.int64)
        executed = np.zeros(len(rows), dtype=np.int64)
        for a in attempts:
            i = where.get(a.episode)
            if i is not None and a.outcome.is_executed_attempt:
                executed[i] += 1
                successes[i] += a.outcome is Outcome.SUCCESS
        return EpisodeCounts(
            episode=np.array([e.episode for e in rows], dtype=np.int64),
            episode_seed=np.array([e.episode_seed for e in rows], dtype=np.uint64),
            successes=successes,
            executed=executed,
            cleared=np.array([e.cleared for e in rows], dtype=np.int64),
            removed=np.array([e.objects_removed for e in rows], dtype=np.int64),
            objects=np.array([e.num_objects for e in rows], dtype=np.int64),
        )


@dataclass(frozen=True)
class Interval:
    """An estimate and its interval, in rate units (0.05 is 5 points).

    ``estimate`` is None where the rate is undefined (zero denominator).
    """

    estimate: float | None
    low: float
    high: float

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2

    @property
    def excludes_zero(self) -> bool:
        return self.low > 0.0 or self.high < 0.0


@dataclass(frozen=True)
class EpisodeIntervals:
    """The three headline rates of a run with their episode-bootstrap intervals."""

    grasp_success_rate: Interval
    completion_rate: Interval
    declutter_rate: Interval


def resample_indices(n: int, resamples: int, rng: np.random.Generator) -> np.ndarray:
    """(resamples, n) int64 episode indices drawn with replacement; (resamples, 0) for n = 0."""
    return rng.integers(0, n, size=(resamples, n)) if n else np.zeros((resamples, 0), dtype=np.int64)


def ratio_replicates(num: np.ndarray, den: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(B,) pooled ratios sum(num[idx_b]) / sum(den[idx_b]); NaN where a resample's denominator is 0.

    Args:
        num, den: (E,) per-episode numerator and denominator counts.
        idx: (B, E) resampled episode indices (:func:`resample_indices`).
    """
    top = num[idx].sum(axis=1).astype(np.float64)
    bottom = den[idx].sum(axis=1).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(bottom > 0, top / np.where(bottom > 0, bottom, 1.0), np.nan)


def percentile_interval(
    estimate: float | None,
    replicates: np.ndarray,
    episodes: int,
    level: float,
    empty: tuple[float, float] = (0.0, 1.0),
) -> Interval:
    """The percentile interval of the defined (non-NaN) replicates, each a (B,) resample over
    (E,) episodes; ``empty`` if there are none or E < :data:`MIN_EPISODES`."""
    defined = replicates[~np.isnan(replicates)]
    if estimate is None or defined.size == 0 or episodes < MIN_EPISODES:
        return Interval(estimate, *empty)
    tail = (1.0 - level) / 2
    low, high = np.quantile(defined, [tail, 1.0 - tail])
    return Interval(estimate, float(low), float(high))


def episode_intervals(counts: EpisodeCounts, settings: BootstrapSettings | None = None) -> EpisodeIntervals:
    """Success, completion and declutter rates with intervals from one set of episode resamples."""
    settings = settings or BootstrapSettings()
    idx = resample_indices(len(counts), settings.resamples, settings.rng())
    ones = np.ones(len(counts), dtype=np.int64)

    def rate(num: np.ndarray, den: np.ndarray) -> Interval:
        estimate = float(num.sum() / den.sum()) if den.sum() > 0 else None
        return percentile_interval(estimate, ratio_replicates(num, den, idx), len(counts), settings.level)

    return EpisodeIntervals(
        grasp_success_rate=rate(counts.successes, counts.executed),
        completion_rate=rate(counts.cleared, ones),
        declutter_rate=rate(counts.removed, counts.objects),
    )


def paired_intervals(
    a: EpisodeCounts, b: EpisodeCounts, settings: BootstrapSettings | None = None
) -> EpisodeIntervals:
    """Rate of ``a`` minus rate of ``b`` over the same episodes, each with its paired interval.

    One resample draws episode indices once and recomputes both runs' pooled rates on those
    episodes; the interval is the percentile interval of the differences. The two runs must
    hold the same episodes with the same seeds (checked here; the run-level checks of task and
    objects are :func:`hggd_sim.protocol.compare.check_pairable`).
    """
    if not (np.array_equal(a.episode, b.episode) and np.array_equal(a.episode_seed, b.episode_seed)):
        raise ValueError("paired runs must hold the same episodes with the same seeds")
    settings = settings or BootstrapSettings()
    idx = resample_indices(len(a), settings.resamples, settings.rng())
    ones = np.ones(len(a), dtype=np.int64)

    def diff(num: str, den: str | None) -> Interval:
        parts = []
        for run in (a, b):
            n = getattr(run, num)
            d = ones if den is None else getattr(run, den)
            parts.append((float(n.sum() / d.sum()) if d.sum() > 0 else None, ratio_replicates(n, d, idx)))
        (ea, ra), (eb, rb) = parts
        estimate = None if ea is None or eb is None else ea - eb
        return percentile_interval(estimate, ra - rb, len(a), settings.level, empty=(-1.0, 1.0))

    return EpisodeIntervals(
        grasp_success_rate=diff("successes", "executed"),
        completion_rate=diff("cleared", None),
        declutter_rate=diff("removed", "objects"),
    )


def episodes_for_half_width(
    half_width: float, episodes: int, target: float = TARGET_HALF_WIDTH
) -> int | None:
    """Episodes that would bring an interval of ``half_width`` from ``episodes`` to ``target``.

    A bootstrap half-width shrinks as 1 / sqrt(n), so n_target = n * (half_width / target)^2
    (rounded up). None where it cannot be said: fewer than :data:`MIN_EPISODES` episodes, or a
    zero-width interval (every episode alike, which more episodes may change).
    """
    if target <= 0:
        raise ValueError(f"target half-width must be positive, got {target}")
    if episodes < MIN_EPISODES or half_width <= 0:
        return None
    return math.ceil(episodes * (half_width / target) ** 2 - 1e-9)
