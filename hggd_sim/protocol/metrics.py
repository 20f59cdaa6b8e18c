"""Benchmark metrics from the records of a run, and the :class:`Summary` of ``summary.json``.

Definitions (pooled over the run, as in the VGN/GIGA clutter-removal protocol):
    grasp success rate = successes / executed attempts, where an executed attempt is any
        attempt whose outcome is not ``no_grasp`` or ``sim_error``
        (see ``Outcome.is_executed_attempt``);
    completion rate = episodes fully cleared / episodes;
    declutter rate = objects removed by grasping / objects (knocked-off objects count
        against it);
    attempts per object = executed attempts / objects removed by grasping.
A rate whose denominator is zero is None (null in JSON).

The headline intervals of the three rates are episode-level (a cluster bootstrap over
episodes, :mod:`hggd_sim.protocol.statistics`): attempts within an episode are not
independent. The attempt-level Wilson interval is kept as a labelled extra; it treats every
attempt as an independent trial and is too narrow on clustered data.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.records import AttemptRecord, EndReason, EpisodeRecord, RecordError
from hggd_sim.protocol.statistics import BootstrapSettings, EpisodeCounts, Interval, episode_intervals


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion.

    Args:
        successes: number of successes, 0 <= successes <= n.
        n: number of trials; n = 0 gives the uninformative interval (0, 1).
        z: standard-normal quantile (1.96 for 95 %).

    Returns:
        (low, high), both in [0, 1].
    """
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if z <= 0:
        raise ValueError(f"z must be positive, got {z}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def executed_attempts(attempts: Sequence[AttemptRecord]) -> int:
    """Number of attempts that count in the success rate's denominator."""
    return sum(a.outcome.is_executed_attempt for a in attempts)


def grasp_success_rate(attempts: Sequence[AttemptRecord]) -> float | None:
    """Successes / executed attempts, None without executed attempts."""
    return _ratio(outcome_counts(attempts)[Outcome.SUCCESS], executed_attempts(attempts))


def completion_rate(episodes: Sequence[EpisodeRecord]) -> float | None:
    """Episodes fully cleared / episodes, None without episodes."""
    return _ratio(sum(e.cleared for e in episodes), len(episodes))


def declutter_rate(episodes: Sequence[EpisodeRecord]) -> float | None:
    """Objects removed by grasping / objects (pooled), None without objects."""
    return _ratio(sum(e.objects_removed for e in episodes), sum(e.num_objects for e in episodes))


def attempts_per_object(attempts: Sequence[AttemptRecord], episodes: Sequence[EpisodeRecord]) -> float | None:
    """Executed attempts per object removed by grasping (1.0 is ideal), None if none removed."""
    return _ratio(executed_attempts(attempts), sum(e.objects_removed for e in episodes))


def outcome_counts(attempts: Sequence[AttemptRecord]) -> dict[Outcome, int]:
    """Attempts per outcome, every outcome present (zeros included), in taxonomy order."""
    counts = dict.fromkeys(Outcome, 0)
    for a in attempts:
        counts[a.outcome] += 1
    return counts


def end_reason_counts(episodes: Sequence[EpisodeRecord]) -> dict[EndReason, int]:
    """Episodes per end reason, every reason present, in declaration order."""
    counts = dict.fromkeys(EndReason, 0)
    for e in episodes:
        counts[e.end_reason] += 1
    return counts


def check_consistent(attempts: Sequence[AttemptRecord], episodes: Sequence[EpisodeRecord]) -> None:
    """Raise RecordError unless the attempt rows are exactly those of the episodes.

    Each episode must appear once, every attempt row must belong to one of the episodes, and
    each episode's ``attempts`` must equal its number of attempt rows.
    """
    per_episode: dict[int, int] = {}
    for e in episodes:
        if e.episode in per_episode:
            raise RecordError(f"episode {e.episode} appears twice")
        per_episode[e.episode] = 0
    for a in attempts:
        if a.episode not in per_episode:
            raise RecordError(f"attempt row of episode {a.episode}, which has no episode row")
        per_episode[a.episode] += 1
    for e in episodes:
        if per_episode[e.episode] != e.attempts:
            raise RecordError(
                f"episode {e.episode} says {e.attempts} attempts but has "
                f"{per_episode[e.episode]} attempt rows"
            )


@dataclass(frozen=True)
class Summary:
    """The content of ``summary.json``. Rates are None where the denominator is zero.

    Attributes:
        task, policy, seed: from the run's config.
        episodes: finished episodes.
        attempts: executed attempts (the success rate's denominator).
        successes: successful attempts.
        grasp_success_rate: successes / attempts.
        grasp_success_rate_ci95: the success rate's episode-bootstrap interval (``interval``
            says how it was made).
        completion_rate: cleared episodes / episodes.
        completion_rate_ci95: its episode-bootstrap interval.
        declutter_rate: objects removed by grasping / objects.
        declutter_rate_ci95: its episode-bootstrap interval.
        grasp_success_rate_ci95_wilson_attempt_level: the Wilson score interval over attempts,
            as if they were independent (an extra: narrower than the episode interval).
        interval: how the episode intervals were made (:meth:`BootstrapSettings.to_dict`:
            method, resamples, seed, level).
        attempts_per_object: attempts / objects removed.
        objects, objects_removed, knocked_off: pooled object counts.
        outcomes: attempt rows per outcome value (every outcome, zeros included).
        end_reasons: episodes per end-reason value.
        median_perception_s, median_planning_s, median_execution_s: medians over the attempt
            rows where that stage ran (None if it never ran).

    A summary.json written before the episode intervals were recorded (no ``interval``) reads
    back with its ``grasp_success_rate_ci95`` (a Wilson interval then) as the attempt-level
    Wilson interval and None for the episode intervals and ``interval``.
    """

    task: str
    policy: str
    seed: int
    episodes: int
    attempts: int
    successes: int
    grasp_success_rate: float | None
    grasp_success_rate_ci95: tuple[float, float] | None
    completion_rate: float | None
    completion_rate_ci95: tuple[float, float] | None
    declutter_rate: float | None
    declutter_rate_ci95: tuple[float, float] | None
    grasp_success_rate_ci95_wilson_attempt_level: tuple[float, float]
    interval: dict[str, Any] | None
    attempts_per_object: float | None
    objects: int
    objects_removed: int
    knocked_off: int
    outcomes: dict[str, int]
    end_reasons: dict[str, int]
    median_perception_s: float | None
    median_planning_s: float | None
    median_execution_s: float | None

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for key in _INTERVAL_KEYS:
            out[key] = None if out[key] is None else list(out[key])
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> Summary:
        values = dict(data)
        if "interval" not in values:  # written before the episode intervals: its CI is Wilson's
            values["grasp_success_rate_ci95_wilson_attempt_level"] = values["grasp_success_rate_ci95"]
            values.update(interval=None, grasp_success_rate_ci95=None)
            values.update(completion_rate_ci95=None, declutter_rate_ci95=None)
        for key in _INTERVAL_KEYS:
            values[key] = None if values[key] is None else tuple(values[key])
        return Summary(**values)


_INTERVAL_KEYS = (
    "grasp_success_rate_ci95",
    "completion_rate_ci95",
    "declutter_rate_ci95",
    "grasp_success_rate_ci95_wilson_attempt_level",
)


def summarize(
    attempts: Sequence[AttemptRecord],
    episodes: Sequence[EpisodeRecord],
    *,
    task: str,
    policy: str,
    seed: int,
    z: float = 1.96,
    bootstrap: BootstrapSettings | None = None,
) -> Summary:
    """The summary of finished episodes and their attempt rows (checked consistent first).

    ``z`` sets the attempt-level Wilson interval; ``bootstrap`` the episode intervals (the
    default settings when None, so that every summary.json is made the same way).
    """
    check_consistent(attempts, episodes)
    bootstrap = bootstrap or BootstrapSettings()
    rates = episode_intervals(EpisodeCounts.from_records(attempts, episodes), bootstrap)
    counts = outcome_counts(attempts)
    n = executed_attempts(attempts)
    successes = counts[Outcome.SUCCESS]
    return Summary(
        task=task,
        policy=policy,
        seed=seed,
        episodes=len(episodes),
        attempts=n,
        successes=successes,
        grasp_success_rate=_ratio(successes, n),
        grasp_success_rate_ci95=_bounds(rates.grasp_success_rate),
        completion_rate=completion_rate(episodes),
        completion_rate_ci95=_bounds(rates.completion_rate),
        declutter_rate=declutter_rate(episodes),
        declutter_rate_ci95=_bounds(rates.declutter_rate),
        grasp_success_rate_ci95_wilson_attempt_level=wilson_interval(successes, n, z),
        interval=bootstrap.to_dict(),
        attempts_per_object=attempts_per_object(attempts, episodes),
        objects=sum(e.num_objects for e in episodes),
        objects_removed=sum(e.objects_removed for e in episodes),
        knocked_off=sum(e.knocked_off for e in episodes),
        outcomes={o.value: c for o, c in counts.items()},
        end_reasons={r.value: c for r, c in end_reason_counts(episodes).items()},
        median_perception_s=_median([a.perception_s for a in attempts]),
        median_planning_s=_median([a.planning_s for a in attempts]),
        median_execution_s=_median([a.execution_s for a in attempts]),
    )


def _bounds(interval: Interval) -> tuple[float, float]:
    return interval.low, interval.high


def _ratio(num: int, den: int) -> float | None:
    return None if den == 0 else num / den


def _median(values: Sequence[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return float(np.median(present)) if present else None
