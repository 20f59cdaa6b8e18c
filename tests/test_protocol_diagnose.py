"""hggd-sim diagnose: an exact replay of a run's attempts on one object, judged."""

from __future__ import annotations

import json

import pytest
from conftest import SMALL_TASK

from hggd_sim.detectors.registry import load_policy
from hggd_sim.postprocess.pipeline import DEFAULT_STAGES
from hggd_sim.protocol.diagnose import DiagnosisError, diagnose, format_diagnosis
from hggd_sim.protocol.records import AttemptRecord
from hggd_sim.protocol.run import RunRequest, run
from hggd_sim.task import load_task

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("diagnose")
    task = root / "small.toml"
    task.write_text(SMALL_TASK)
    out = root / "run"
    run(RunRequest(load_task(task), load_policy("antipodal"), 2, 5, out), progress=False)
    return out


def _rows(out):
    return [AttemptRecord.from_json(line) for line in (out / "attempts.jsonl").read_text().splitlines()]


def test_every_attempt_on_the_object_is_replayed_and_judged(small_run):
    rows = [r for r in _rows(small_run) if r.object_name is not None]
    name = rows[0].object_name
    on_object = [(r.episode, r.attempt, r.outcome.value) for r in rows if r.object_name == name]
    found = diagnose(small_run, name)
    assert [(d.episode, d.attempt, d.outcome) for d in found] == on_object
    assert all(d.replayed for d in found)  # the judging did not change the simulation
    for d in found:
        assert 0 <= d.candidates_covering <= d.labels  # the raw grasps, before the pipeline
        assert 0 <= d.returned_covering <= d.labels
        assert d.quality is not None and 0.0 <= d.quality <= 1.0 and d.free is not None
        assert abs(sum(v * v for v in d.up_in_object) - 1.0) < 1e-3
    text = format_diagnosis(found)
    assert text.splitlines()[0].split()[:3] == ["episode", "attempt", "outcome"]
    assert len(text.splitlines()) >= len(found) + 1


def test_a_row_the_replay_does_not_give_is_flagged(small_run, tmp_path):
    copy = tmp_path / "run"
    copy.mkdir()
    for f in ("config.json", "episodes.jsonl"):
        (copy / f).write_text((small_run / f).read_text())
    lines = (small_run / "attempts.jsonl").read_text().splitlines()
    first = json.loads(lines[0])
    first["grasp"]["score"] += 1.0  # a row the detector never gave
    lines[0] = json.dumps(first)
    (copy / "attempts.jsonl").write_text("\n".join(lines) + "\n")
    found = diagnose(copy, first["object_name"], episodes=[first["episode"]])
    flags = {(d.episode, d.attempt): d.replayed for d in found}
    assert flags[(first["episode"], first["attempt"])] is False
    assert "diverged" in format_diagnosis(found)


def test_a_run_whose_settings_no_longer_resolve_is_refused(small_run, tmp_path):
    copy = tmp_path / "run"
    copy.mkdir()
    for f in ("attempts.jsonl", "episodes.jsonl"):
        (copy / f).write_text((small_run / f).read_text())
    config = json.loads((small_run / "config.json").read_text())
    config["task_settings"]["gripper"] = "another-gripper"  # code, not a setting: cannot be rebuilt
    (copy / "config.json").write_text(json.dumps(config))
    name = next(r.object_name for r in _rows(small_run) if r.object_name)
    with pytest.raises(DiagnosisError, match="task_settings.gripper"):
        diagnose(copy, name)


def test_a_stored_pipeline_that_no_longer_loads_is_refused(small_run, tmp_path):
    copy = tmp_path / "run"
    copy.mkdir()
    for f in ("attempts.jsonl", "episodes.jsonl"):
        (copy / f).write_text((small_run / f).read_text())
    config = json.loads((small_run / "config.json").read_text())
    assert [t["stage"] for t in config["policy_settings"]["pipeline"]] == list(DEFAULT_STAGES)
    config["policy_settings"]["pipeline"][2]["stage"] = "no-such-stage"
    (copy / "config.json").write_text(json.dumps(config))
    name = next(r.object_name for r in _rows(small_run) if r.object_name)
    with pytest.raises(DiagnosisError, match=r"pipeline\[2\]\.stage"):
        diagnose(copy, name)


def test_an_object_never_attempted_is_refused(small_run):
    with pytest.raises(DiagnosisError, match="no finished episode"):
        diagnose(small_run, "no-such-object")


def test_episodes_may_be_any_iterable(small_run):
    rows = [r for r in _rows(small_run) if r.object_name is not None]
    by_object: dict[str, set[int]] = {}
    for r in rows:
        by_object.setdefault(r.object_name, set()).add(r.episode)
    name, episodes = max(by_object.items(), key=lambda item: len(item[1]))
    assert len(episodes) >= 2  # the run attempts some object in two episodes
    chosen = sorted(episodes)[1:2]  # one of them: the other is filtered out
    found = diagnose(small_run, name, episodes=(e for e in chosen))  # a generator, read once
    assert found and sorted({d.episode for d in found}) == chosen
