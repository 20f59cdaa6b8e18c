"""Metrics against values computed by hand from a small hand-written run."""

# ruff: noqa: E501  (the fixture rows are written out in full, one JSON object per line)

from __future__ import annotations

import json
import math

import pytest

from hggd_sim.protocol.metrics import (
    Summary,
    attempts_per_object,
    check_consistent,
    completion_rate,
    declutter_rate,
    grasp_success_rate,
    outcome_counts,
    summarize,
    wilson_interval,
)
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.records import AttemptRecord, EpisodeRecord, RecordError
from hggd_sim.protocol.statistics import BootstrapSettings, EpisodeCounts, episode_intervals

P = "[[1,0,0,0.1],[0,1,0,0],[0,0,1,0.02],[0,0,0,1]]"
G = '{"T_world_grasp":' + P + ',"width_m":0.04,"score":0.9}'

# Four episodes, twelve attempt rows. Perception 0.1 .. 1.2 s; planning absent (null) where no
# grasp was chosen; execution absent where nothing was executed.
ATTEMPTS_JSONL = "\n".join(
    line.replace("GRASP", G)
    for line in [
        # episode 0: 3 objects, cleared in 4 attempts
        '{"episode":0,"episode_seed":11,"attempt":0,"grasp":GRASP,"outcome":"success","object_index":0,"object_name":"mug","knocked_off":[],"perception_s":0.1,"planning_s":0.02,"execution_s":4.0}',
        '{"episode":0,"episode_seed":11,"attempt":1,"grasp":GRASP,"outcome":"empty","object_index":1,"object_name":"can","knocked_off":[],"perception_s":0.2,"planning_s":0.04,"execution_s":3.0}',
        '{"episode":0,"episode_seed":11,"attempt":2,"grasp":GRASP,"outcome":"success","object_index":1,"object_name":"can","knocked_off":[],"perception_s":0.3,"planning_s":0.06,"execution_s":5.0}',
        '{"episode":0,"episode_seed":11,"attempt":3,"grasp":GRASP,"outcome":"success","object_index":2,"object_name":"box","knocked_off":[],"perception_s":0.4,"planning_s":0.08,"execution_s":6.0}',
        # episode 1: 4 objects, one removed, one knocked off, two failures in a row
        '{"episode":1,"episode_seed":22,"attempt":0,"grasp":GRASP,"outcome":"success","object_index":0,"object_name":"mug","knocked_off":[],"perception_s":0.5,"planning_s":0.10,"execution_s":7.0}',
        '{"episode":1,"episode_seed":22,"attempt":1,"grasp":GRASP,"outcome":"collision","object_index":1,"object_name":"can","knocked_off":["drill"],"perception_s":0.6,"planning_s":0.12,"execution_s":1.0}',
        '{"episode":1,"episode_seed":22,"attempt":2,"grasp":GRASP,"outcome":"slipped","object_index":2,"object_name":"box","knocked_off":[],"perception_s":0.7,"planning_s":0.14,"execution_s":8.0}',
        # episode 2: 2 objects, unreachable, success, then no grasp
        '{"episode":2,"episode_seed":33,"attempt":0,"grasp":GRASP,"outcome":"unreachable","object_index":0,"object_name":"mug","knocked_off":[],"perception_s":0.8,"planning_s":0.16,"execution_s":null}',
        '{"episode":2,"episode_seed":33,"attempt":1,"grasp":GRASP,"outcome":"success","object_index":0,"object_name":"mug","knocked_off":[],"perception_s":0.9,"planning_s":0.18,"execution_s":9.0}',
        '{"episode":2,"episode_seed":33,"attempt":2,"grasp":null,"outcome":"no_grasp","object_index":null,"object_name":null,"knocked_off":[],"perception_s":1.0,"planning_s":null,"execution_s":null}',
        # episode 3: 3 objects, a success, then the simulation failed
        '{"episode":3,"episode_seed":44,"attempt":0,"grasp":GRASP,"outcome":"success","object_index":1,"object_name":"can","knocked_off":[],"perception_s":1.1,"planning_s":0.20,"execution_s":10.0}',
        '{"episode":3,"episode_seed":44,"attempt":1,"grasp":null,"outcome":"sim_error","object_index":null,"object_name":null,"knocked_off":[],"perception_s":1.2,"planning_s":null,"execution_s":null}',
    ]
)

EPISODES_JSONL = "\n".join(
    [
        '{"episode":0,"episode_seed":11,"task":"pile","policy":"oracle","num_objects":3,"objects_removed":3,"attempts":4,"cleared":true,"end_reason":"cleared","knocked_off":0,"wall_s":20.0}',
        '{"episode":1,"episode_seed":22,"task":"pile","policy":"oracle","num_objects":4,"objects_removed":1,"attempts":3,"cleared":false,"end_reason":"consecutive_failures","knocked_off":1,"wall_s":18.0}',
        '{"episode":2,"episode_seed":33,"task":"pile","policy":"oracle","num_objects":2,"objects_removed":1,"attempts":3,"cleared":false,"end_reason":"no_grasp","knocked_off":0,"wall_s":12.0}',
        '{"episode":3,"episode_seed":44,"task":"pile","policy":"oracle","num_objects":3,"objects_removed":1,"attempts":2,"cleared":false,"end_reason":"sim_error","knocked_off":0,"wall_s":9.0}',
    ]
)


@pytest.fixture
def run_files(tmp_path):
    (tmp_path / "attempts.jsonl").write_text(ATTEMPTS_JSONL + "\n")
    (tmp_path / "episodes.jsonl").write_text(EPISODES_JSONL + "\n")
    attempts = [
        AttemptRecord.from_json(line) for line in (tmp_path / "attempts.jsonl").read_text().splitlines()
    ]
    episodes = [
        EpisodeRecord.from_json(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()
    ]
    return attempts, episodes


def test_wilson_interval_hand_values():
    # 8/10: p = 0.8, z^2/n = 0.38416; centre 0.99208 / 1.38416 = 0.716738,
    # half-width 1.96 * sqrt(0.016 + 0.009604) / 1.38416 = 0.226581.
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.490157, abs=1e-6)
    assert hi == pytest.approx(0.943319, abs=1e-6)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    # 0/10: the lower bound is exactly 0, the upper z^2 / (n + z^2).
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(3.8416 / 13.8416, abs=1e-12)
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(10 / 13.8416, abs=1e-12)
    # a larger z widens the interval; z <= 0 is refused
    assert wilson_interval(8, 10, z=2.576)[0] < 0.490157
    with pytest.raises(ValueError):
        wilson_interval(11, 10)
    with pytest.raises(ValueError):
        wilson_interval(1, 2, z=0.0)


def test_rates_by_hand(run_files):
    attempts, episodes = run_files
    # 6 successes; 12 rows minus one no_grasp and one sim_error = 10 executed attempts.
    assert grasp_success_rate(attempts) == pytest.approx(0.6)
    assert completion_rate(episodes) == pytest.approx(1 / 4)
    # removed 3 + 1 + 1 + 1 = 6 of 3 + 4 + 2 + 3 = 12 objects
    assert declutter_rate(episodes) == pytest.approx(0.5)
    assert attempts_per_object(attempts, episodes) == pytest.approx(10 / 6)
    counts = outcome_counts(attempts)
    assert counts == {
        Outcome.SUCCESS: 6,
        Outcome.NO_GRASP: 1,
        Outcome.UNREACHABLE: 1,
        Outcome.COLLISION: 1,
        Outcome.EMPTY: 1,
        Outcome.SLIPPED: 1,
        Outcome.SIM_ERROR: 1,
    }


def test_rates_without_data_are_none():
    assert grasp_success_rate([]) is None
    assert completion_rate([]) is None
    assert declutter_rate([]) is None
    assert attempts_per_object([], []) is None


def test_summary_by_hand(run_files, tmp_path):
    attempts, episodes = run_files
    s = summarize(attempts, episodes, task="pile", policy="oracle", seed=0)
    data = json.loads(s.to_json())
    expected = {
        "task": "pile",
        "policy": "oracle",
        "seed": 0,
        "episodes": 4,
        "attempts": 10,
        "successes": 6,
        "grasp_success_rate": 0.6,
        "completion_rate": 0.25,
        "declutter_rate": 0.5,
        "objects": 12,
        "objects_removed": 6,
        "knocked_off": 1,
        "outcomes": {
            "success": 6,
            "no_grasp": 1,
            "unreachable": 1,
            "collision": 1,
            "empty": 1,
            "slipped": 1,
            "sim_error": 1,
        },
        "end_reasons": {
            "cleared": 1,
            "emptied": 0,
            "no_grasp": 1,
            "max_attempts": 0,
            "consecutive_failures": 1,
            "sim_error": 1,
        },
    }
    for key, value in expected.items():
        assert data[key] == pytest.approx(value), key
    assert data["attempts_per_object"] == pytest.approx(10 / 6)
    # The attempt-level extra, Wilson for 6/10: centre 0.79208 / 1.38416, half 1.96 sqrt(0.024 +
    # 0.009604) / 1.38416.
    lo, hi = data["grasp_success_rate_ci95_wilson_attempt_level"]
    assert lo == pytest.approx(0.312670, abs=1e-6) and hi == pytest.approx(0.831822, abs=1e-6)
    # The headline intervals are the episode bootstrap's with the recorded default settings.
    assert data["interval"] == {
        "method": "episode_bootstrap_percentile",
        "resamples": 2000,
        "seed": 0,
        "level": 0.95,
    }
    rates = episode_intervals(EpisodeCounts.from_records(attempts, episodes), BootstrapSettings())
    for key, rate in (
        ("grasp_success_rate_ci95", rates.grasp_success_rate),
        ("completion_rate_ci95", rates.completion_rate),
        ("declutter_rate_ci95", rates.declutter_rate),
    ):
        assert data[key] == [rate.low, rate.high], key
    # Per episode the success rates are 3/4, 1/3, 1/2, 1/1 and the completions 1, 0, 0, 0: every
    # resample's pooled rate lies between the extremes, and the interval holds the estimate.
    lo, hi = data["grasp_success_rate_ci95"]
    assert 1 / 3 <= lo < 0.6 < hi <= 1.0
    assert data["completion_rate_ci95"][0] == 0.0 and 0.25 < data["completion_rate_ci95"][1] <= 1.0
    # The resampling seed is recorded; another seed changes the intervals only, not the rates.
    other = summarize(
        attempts, episodes, task="pile", policy="oracle", seed=0, bootstrap=BootstrapSettings(seed=1)
    )
    assert other.interval["seed"] == 1 and other.grasp_success_rate == s.grasp_success_rate
    # perception over all 12 rows: (0.6 + 0.7) / 2; planning over the 10 rows that planned:
    # (0.10 + 0.12) / 2; execution over the 9 executed rows 1,3,4,5,6,7,8,9,10: 6.
    assert data["median_perception_s"] == pytest.approx(0.65)
    assert data["median_planning_s"] == pytest.approx(0.11)
    assert data["median_execution_s"] == pytest.approx(6.0)
    assert Summary.from_dict(data) == s


def test_summary_json_written_before_episode_intervals_reads_back(run_files):
    attempts, episodes = run_files
    data = summarize(attempts, episodes, task="pile", policy="oracle", seed=0).to_dict()
    old = {
        k: v for k, v in data.items() if k not in ("completion_rate_ci95", "declutter_rate_ci95", "interval")
    }
    old["grasp_success_rate_ci95"] = old.pop("grasp_success_rate_ci95_wilson_attempt_level")
    s = Summary.from_dict(old)
    assert s.grasp_success_rate_ci95_wilson_attempt_level == tuple(old["grasp_success_rate_ci95"])
    assert s.grasp_success_rate_ci95 is None and s.interval is None and s.completion_rate_ci95 is None
    assert json.loads(s.to_json())["grasp_success_rate_ci95"] is None


def test_empty_summary_is_valid_json():
    s = summarize([], [], task="pile", policy="random", seed=7)
    data = json.loads(s.to_json())
    assert data["grasp_success_rate"] is None and data["grasp_success_rate_ci95"] == [0.0, 1.0]
    assert data["grasp_success_rate_ci95_wilson_attempt_level"] == [0.0, 1.0]
    assert data["completion_rate_ci95"] == [0.0, 1.0] and data["declutter_rate_ci95"] == [0.0, 1.0]
    assert data["median_execution_s"] is None and data["episodes"] == 0
    assert not any(isinstance(v, float) and math.isnan(v) for v in data.values())


def test_inconsistent_records_are_refused(run_files):
    attempts, episodes = run_files
    with pytest.raises(RecordError, match="episode 3 says 2 attempts but has 1 attempt rows"):
        check_consistent(attempts[:-1], episodes)
    with pytest.raises(RecordError, match="attempt row of episode 3, which has no episode row"):
        summarize(attempts, episodes[:3], task="pile", policy="oracle", seed=0)
    with pytest.raises(RecordError, match="appears twice"):
        check_consistent(attempts, [*episodes, episodes[0]])
