"""Paired comparison of two runs on the same episodes: ``hggd-sim compare RUN_A RUN_B``.

Two policies run on the same task, objects and run seed meet the same scenes episode by
episode, so their difference is judged on paired episodes
(:func:`hggd_sim.protocol.statistics.paired_intervals`): far tighter than two independent
intervals. Runs that do not share the task, the object set, the episode rules and every
episode (index, seed and number of objects) are refused with :class:`PairingError`.

A verdict "A beats B" is given only where the difference's interval excludes 0.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hggd_sim.errors import HggdSimError
from hggd_sim.protocol.statistics import (
    BootstrapSettings,
    EpisodeCounts,
    EpisodeIntervals,
    Interval,
    episode_intervals,
    paired_intervals,
)
from hggd_sim.protocol.store import RunConfig, read_finished

#: The compared rates: (attribute of EpisodeIntervals, name in words).
RATES = (
    ("grasp_success_rate", "grasp success rate"),
    ("completion_rate", "completion rate"),
    ("declutter_rate", "declutter rate"),
)


class PairingError(HggdSimError):
    """Two runs that cannot be compared episode by episode; the message says what differs."""


@dataclass(frozen=True)
class PairedComparison:
    """Run A minus run B over their shared episodes.

    Attributes:
        label_a, label_b: what the runs are called (their policies, or their paths when the
            policies share a name).
        task: the shared task.
        episodes: the number of paired episodes.
        rates_a, rates_b: each run's pooled rates (with their own episode intervals).
        difference: A minus B per rate, with its paired interval.
        settings: how the intervals were resampled.
    """

    label_a: str
    label_b: str
    task: str
    episodes: int
    rates_a: EpisodeIntervals
    rates_b: EpisodeIntervals
    difference: EpisodeIntervals
    settings: BootstrapSettings

    def verdict(self, rate: str) -> str:
        """ "A beats B on <rate>" where the interval excludes 0, else that none is shown."""
        words = dict(RATES)[rate]
        d: Interval = getattr(self.difference, rate)
        if d.estimate is None:
            return f"{words}: undefined for one of the runs"
        if d.excludes_zero:
            winner, loser = (self.label_a, self.label_b) if d.low > 0 else (self.label_b, self.label_a)
            return f"{winner} beats {loser} on {words}"
        return f"no difference shown on {words} (the interval includes 0)"


def check_pairable(
    config_a: RunConfig, counts_a: EpisodeCounts, config_b: RunConfig, counts_b: EpisodeCounts, where: str
) -> None:
    """Raise PairingError unless the two runs share task, objects, episode rules and episodes.

    ``where`` names the two runs in the message (e.g. "A/run vs B/run").
    """

    def objects(c: RunConfig) -> Any:
        return (c.task_settings.get("scene") or {}).get("objects", "<unrecorded>")

    for what, va, vb in (
        ("task", config_a.task, config_b.task),
        ("object set (task_settings.scene.objects)", objects(config_a), objects(config_b)),
        ("episode rules (protocol)", config_a.protocol, config_b.protocol),
    ):
        if va != vb:
            raise PairingError(f"{where}: not paired: the {what} differs ({va!r} vs {vb!r})")
    if not len(counts_a):
        raise PairingError(f"{where}: not paired: no finished episodes")
    if not np.array_equal(counts_a.episode, counts_b.episode):
        only_a = sorted(set(counts_a.episode.tolist()) - set(counts_b.episode.tolist()))
        only_b = sorted(set(counts_b.episode.tolist()) - set(counts_a.episode.tolist()))
        raise PairingError(
            f"{where}: not paired: the finished episodes differ ({len(only_a)} only in the first, "
            f"e.g. {only_a[:3]}; {len(only_b)} only in the second, e.g. {only_b[:3]})"
        )
    for name in ("episode_seed", "objects"):
        differ = np.flatnonzero(getattr(counts_a, name) != getattr(counts_b, name))
        if differ.size:
            first = int(counts_a.episode[differ[0]])
            what = "seeds (another run seed)" if name == "episode_seed" else "numbers of objects"
            raise PairingError(
                f"{where}: not paired: {differ.size} of {len(counts_a)} episodes have different {what}, "
                f"first episode {first}"
            )


def compare_counts(
    label_a: str,
    config_a: RunConfig,
    counts_a: EpisodeCounts,
    label_b: str,
    config_b: RunConfig,
    counts_b: EpisodeCounts,
    settings: BootstrapSettings | None = None,
    where: str | None = None,
) -> PairedComparison:
    """The paired comparison of two runs' counts (checked pairable first; ``where`` names the
    runs in the error, by default their labels)."""
    settings = settings or BootstrapSettings()
    check_pairable(config_a, counts_a, config_b, counts_b, where or f"{label_a} vs {label_b}")
    return PairedComparison(
        label_a,
        label_b,
        config_a.task,
        len(counts_a),
        episode_intervals(counts_a, settings),
        episode_intervals(counts_b, settings),
        paired_intervals(counts_a, counts_b, settings),
        settings,
    )


def compare_runs(
    run_a: str | os.PathLike[str], run_b: str | os.PathLike[str], settings: BootstrapSettings | None = None
) -> PairedComparison:
    """Read two run directories (finished episodes only) and compare them episode by episode."""
    read = [read_finished(run) for run in (run_a, run_b)]
    (config_a, episodes_a, attempts_a), (config_b, episodes_b, attempts_b) = read
    label_a, label_b = config_a.policy, config_b.policy
    if label_a == label_b:
        label_a, label_b = str(Path(run_a)), str(Path(run_b))
    return compare_counts(
        label_a,
        config_a,
        EpisodeCounts.from_records(attempts_a, episodes_a),
        label_b,
        config_b,
        EpisodeCounts.from_records(attempts_b, episodes_b),
        settings,
        f"{run_a} vs {run_b}",
    )


def format_comparison(c: PairedComparison) -> str:
    """The table ``hggd-sim compare`` prints: each rate of A and B, A - B with its interval, the verdict."""
    s = c.settings
    lines = [
        f"task {c.task}: A = {c.label_a}, B = {c.label_b}, {c.episodes} paired episodes",
        f"{100 * s.level:.0f} % intervals: percentile bootstrap over paired episodes "
        f"({s.resamples} resamples, seed {s.seed})",
        "",
        f"{'rate':<20} {'A %':>6} {'B %':>6} {'A - B points':>14} {'interval':>18}  verdict",
    ]
    for rate, words in RATES:
        a, b, d = (getattr(x, rate) for x in (c.rates_a, c.rates_b, c.difference))
        interval = "-" if d.estimate is None else f"({_points(d.low)}, {_points(d.high)})"
        lines.append(
            f"{words:<20} {_pct(a.estimate):>6} {_pct(b.estimate):>6} "
            f"{_points(d.estimate):>14} {interval:>18}  {c.verdict(rate)}"
        )
    return "\n".join(lines)


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}"


def _points(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:+.1f}"
