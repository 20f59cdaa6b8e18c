"""Episode-level intervals: coverage on clustered data, paired differences by hand."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hggd_sim.protocol.metrics import wilson_interval
from hggd_sim.protocol.records import AttemptRecord, ChosenGrasp, EndReason, EpisodeRecord
from hggd_sim.protocol.statistics import (
    BootstrapSettings,
    EpisodeCounts,
    Interval,
    episode_intervals,
    episodes_for_half_width,
    paired_intervals,
    ratio_replicates,
    resample_indices,
)

GRASP = ChosenGrasp(np.eye(4), 0.05, 1.0)


def _counts(successes, executed, cleared=None, removed=None, objects=None, seeds=None) -> EpisodeCounts:
    n = len(successes)
    return EpisodeCounts(
        episode=np.arange(n, dtype=np.int64),
        episode_seed=np.asarray(seeds if seeds is not None else 1000 + np.arange(n), dtype=np.uint64),
        successes=np.asarray(successes, dtype=np.int64),
        executed=np.asarray(executed, dtype=np.int64),
        cleared=np.asarray(cleared if cleared is not None else np.zeros(n), dtype=np.int64),
        removed=np.asarray(removed if removed is not None else successes, dtype=np.int64),
        objects=np.asarray(objects if objects is not None else executed, dtype=np.int64),
    )


def test_episode_bootstrap_covers_clustered_rate_and_wilson_does_not():
    # Each episode has its own success probability, Beta(3.4, 0.6) around the true 0.85 (the
    # intra-episode correlation is 1 / (3.4 + 0.6 + 1) = 0.2), and 5-10 attempts drawn
    # independently of it, so the pooled rate estimates 0.85. 200 runs of 60 episodes.
    true_rate, episodes, replicates = 0.85, 60, 200
    rng = np.random.default_rng(20261222)
    covered_bootstrap = covered_wilson = 0
    widths = []
    for i in range(replicates):
        p = rng.beta(3.4, 0.6, size=episodes)
        attempts = rng.integers(5, 11, size=episodes)
        successes = rng.binomial(attempts, p)
        counts = _counts(successes, attempts)
        gsr = episode_intervals(counts, BootstrapSettings(resamples=1000, seed=i)).grasp_success_rate
        lo, hi = wilson_interval(int(successes.sum()), int(attempts.sum()))
        covered_bootstrap += gsr.low <= true_rate <= gsr.high
        covered_wilson += lo <= true_rate <= hi
        widths.append((gsr.high - gsr.low) / (hi - lo))
    assert 0.90 <= covered_bootstrap / replicates <= 0.99
    assert covered_wilson / replicates < 0.85
    # the design effect 1 + (7.5 mean attempts - 1) * 0.2 = 2.3: the honest interval is sqrt(2.3) = 1.5x wider
    assert 1.3 < np.median(widths) < 2.0


def test_independent_attempts_give_bootstrap_close_to_wilson():
    # One attempt per episode: clusters are single trials, the bootstrap is the binomial one.
    rng = np.random.default_rng(5)
    successes = rng.binomial(1, 0.7, size=400)
    gsr = episode_intervals(_counts(successes, np.ones(400))).grasp_success_rate
    lo, hi = wilson_interval(int(successes.sum()), 400)
    assert gsr.low == pytest.approx(lo, abs=0.01) and gsr.high == pytest.approx(hi, abs=0.01)


# Three episodes of two policies on the same seeds: (successes, executed, cleared, removed, objects).
A_ROWS = [(3, 4, 1, 3, 3), (2, 2, 1, 2, 2), (1, 3, 0, 1, 4)]
B_ROWS = [(2, 4, 0, 2, 3), (2, 3, 1, 2, 2), (1, 2, 0, 1, 4)]


def _from_rows(rows) -> EpisodeCounts:
    return _counts(*zip(*rows, strict=True))


def test_paired_difference_by_hand():
    a, b = _from_rows(A_ROWS), _from_rows(B_ROWS)
    settings = BootstrapSettings(resamples=4000, seed=3)
    d = paired_intervals(a, b, settings)
    # success: A 6/9, B 5/9 -> +1/9; completion: 2/3 - 1/3; declutter: 6/9 - 5/9.
    assert d.grasp_success_rate.estimate == pytest.approx(1 / 9)
    assert d.completion_rate.estimate == pytest.approx(1 / 3)
    assert d.declutter_rate.estimate == pytest.approx(1 / 9)
    # Every resample is one of the 27 index triples: the interval lies within the range of their
    # differences; episode 2 three times gives 3/9 - 3/6 = -1/6, episode 1 three times 1 - 2/3.
    triples = list(itertools.product(range(3), repeat=3))

    def gsr(rows, t):
        return sum(rows[i][0] for i in t) / sum(rows[i][1] for i in t)

    values = sorted(gsr(A_ROWS, t) - gsr(B_ROWS, t) for t in triples)
    assert values[0] == pytest.approx(-1 / 6) and values[-1] == pytest.approx(1 / 3)
    assert values[0] <= d.grasp_success_rate.low < 1 / 9 < d.grasp_success_rate.high <= values[-1]
    # The same resamples recomputed one by one in plain Python give the same percentiles.
    idx = settings.rng().integers(0, 3, size=(settings.resamples, 3))
    by_hand = [gsr(A_ROWS, row) - gsr(B_ROWS, row) for row in idx.tolist()]
    lo, hi = np.quantile(by_hand, [0.025, 0.975])
    assert d.grasp_success_rate.low == pytest.approx(lo, abs=1e-12)
    assert d.grasp_success_rate.high == pytest.approx(hi, abs=1e-12)
    # The exact bootstrap distribution over the 27 equally likely triples: the resampled share of
    # differences at or below the estimate matches it within sampling error.
    exact = np.mean([v <= 1 / 9 + 1e-12 for v in values])
    assert np.mean(np.array(by_hand) <= 1 / 9 + 1e-12) == pytest.approx(exact, abs=0.03)
    # A policy against itself: the difference is exactly 0 in every resample.
    same = paired_intervals(a, a, settings).grasp_success_rate
    assert (same.estimate, same.low, same.high) == (0.0, 0.0, 0.0)


def test_paired_refuses_other_episodes():
    a = _from_rows(A_ROWS)
    with pytest.raises(ValueError, match="same episodes with the same seeds"):
        paired_intervals(a, _counts([1, 1, 1], [2, 2, 2], seeds=[7, 8, 9]))


def test_resampling_is_seeded_and_vectorised():
    rng = np.random.default_rng(1)
    executed = rng.integers(3, 9, size=30)
    counts = _counts(rng.binomial(executed, 0.8), executed)
    one = episode_intervals(counts, BootstrapSettings(seed=11))
    assert one == episode_intervals(counts, BootstrapSettings(seed=11))
    assert one != episode_intervals(counts, BootstrapSettings(seed=12))
    idx = resample_indices(3, 5, np.random.default_rng(0))
    assert idx.shape == (5, 3) and idx.min() >= 0 and idx.max() <= 2
    r = ratio_replicates(np.array([1, 0]), np.array([2, 0]), np.array([[0, 0], [1, 1], [0, 1]]))
    assert r[0] == 0.5 and np.isnan(r[1]) and r[2] == 0.5


def test_degenerate_rates():
    # every episode cleared: a zero-width completion interval; no executed attempt: (0, 1)
    counts = _counts([0, 0], [0, 0], cleared=[1, 1], removed=[0, 0], objects=[2, 2])
    rates = episode_intervals(counts)
    assert rates.grasp_success_rate.estimate is None
    assert (rates.grasp_success_rate.low, rates.grasp_success_rate.high) == (0.0, 1.0)
    assert (rates.completion_rate.estimate, rates.completion_rate.low, rates.completion_rate.high) == (
        1,
        1,
        1,
    )
    empty = episode_intervals(_counts([], []))
    assert empty.completion_rate.estimate is None
    # one episode says nothing about how episodes vary: uninformative, not zero-width
    one = episode_intervals(_counts([7], [9], cleared=[1]))
    assert one.grasp_success_rate.estimate == pytest.approx(7 / 9)
    assert (one.grasp_success_rate.low, one.grasp_success_rate.high) == (0.0, 1.0)
    assert (one.completion_rate.low, one.completion_rate.high) == (0.0, 1.0)
    single = _counts([7], [9])
    assert paired_intervals(single, single).grasp_success_rate == Interval(0.0, -1.0, 1.0)


def test_episodes_for_half_width():
    # +-4.2 points from 120 episodes: 120 * (4.2 / 2)^2 = 529.2 -> 530 episodes; +-2 stays 120.
    assert episodes_for_half_width(0.042, 120) == 530
    assert episodes_for_half_width(0.02, 120) == 120
    assert episodes_for_half_width(0.01, 120, target=0.005) == 480
    assert episodes_for_half_width(0.0, 120) is None and episodes_for_half_width(0.03, 1) is None
    with pytest.raises(ValueError):
        episodes_for_half_width(0.03, 10, target=0.0)


def test_settings_are_checked():
    for bad in ({"resamples": 10}, {"seed": -1}, {"level": 1.0}, {"resamples": True}):
        with pytest.raises(ValueError):
            BootstrapSettings(**bad)
    assert BootstrapSettings().to_dict() == {
        "method": "episode_bootstrap_percentile",
        "resamples": 2000,
        "seed": 0,
        "level": 0.95,
    }


def test_counts_from_records_skip_unexecuted_and_unfinished():
    def row(episode, attempt, outcome):
        grasp = None if outcome in ("no_grasp", "sim_error") else GRASP
        return AttemptRecord(episode, 50 + episode, attempt, grasp, outcome, None, None, (), 0.1, None, None)

    attempts = [row(1, 0, "success"), row(1, 1, "no_grasp"), row(0, 0, "slipped"), row(0, 1, "success")]
    attempts += [row(0, 2, "sim_error"), row(4, 0, "success")]  # episode 4 is unfinished
    episodes = [
        EpisodeRecord(1, 51, "pile", "x", 2, 1, 2, False, EndReason.NO_GRASP, 0, 1.0),
        EpisodeRecord(0, 50, "pile", "x", 3, 1, 3, False, EndReason.SIM_ERROR, 1, 1.0),
    ]
    c = EpisodeCounts.from_records(attempts, episodes)
    assert c.episode.tolist() == [0, 1] and c.episode_seed.tolist() == [50, 51]
    assert c.successes.tolist() == [1, 1] and c.executed.tolist() == [2, 1]
    assert c.cleared.tolist() == [0, 0] and c.removed.tolist() == [1, 1] and c.objects.tolist() == [3, 2]
