"""End-to-end runs: an episode's rows, a killed-and-resumed run equal to an unbroken one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import ORACLE_FAST, SMALL_TASK

from hggd_sim.detectors.registry import load_policy
from hggd_sim.protocol.records import AttemptRecord, EpisodeRecord
from hggd_sim.protocol.run import RunRequest, run
from hggd_sim.task import load_task


@pytest.fixture(scope="module")
def small_task(tmp_path_factory):
    path = tmp_path_factory.mktemp("task") / "small.toml"
    path.write_text(SMALL_TASK)
    return path


def _rows(out):
    attempts = [AttemptRecord.from_json(line) for line in (out / "attempts.jsonl").read_text().splitlines()]
    episodes = [EpisodeRecord.from_json(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    return attempts, episodes


def _deterministic(attempt: AttemptRecord) -> tuple:
    grasp = None if attempt.grasp is None else (attempt.grasp.T_world_grasp, attempt.grasp.width_m)
    return (
        attempt.episode,
        attempt.episode_seed,
        attempt.attempt,
        attempt.outcome,
        attempt.object_name,
        grasp,
    )


def test_episode_rows_are_consistent(small_task, tmp_path):
    summary = run(
        RunRequest(load_task(small_task), load_policy(ORACLE_FAST), 2, 3, tmp_path / "run"), progress=False
    )
    attempts, episodes = _rows(tmp_path / "run")
    assert [e.episode for e in episodes] == [0, 1]
    for e in episodes:
        rows = [a for a in attempts if a.episode == e.episode]
        assert [a.attempt for a in rows] == list(range(e.attempts))
        assert e.objects_removed == sum(a.outcome == "success" for a in rows)
        assert 2 <= e.num_objects <= 3 and e.attempts <= 4
        assert e.cleared == (e.objects_removed == e.num_objects)
    d = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert d["episodes"] == 2 and d["task"] == "small" and d["policy"] == "oracle-fast" and d["seed"] == 3
    assert d["grasp_success_rate"] == summary.grasp_success_rate


def test_killed_run_resumes_to_the_unbroken_result(small_task, tmp_path):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    base = [
        sys.executable,
        "-m",
        "hggd_sim.cli",
        "run",
        "--task",
        str(small_task),
        "--policy",
        ORACLE_FAST,
        "--episodes",
        "2",
        "--seed",
        "5",
        "--quiet",
    ]
    unbroken = tmp_path / "unbroken"
    subprocess.run([*base, "--out", str(unbroken)], check=True, env=env, capture_output=True)

    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [*base, "--out", str(killed)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 120
    episodes = killed / "episodes.jsonl"
    while time.time() < deadline and proc.poll() is None:
        if episodes.exists() and len(episodes.read_text().splitlines()) >= 1:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = len(episodes.read_text().splitlines())
    assert done_before < 2, "the run finished before it could be killed"

    subprocess.run([*base, "--out", str(killed), "--resume"], check=True, env=env, capture_output=True)
    a_rows, a_eps = _rows(unbroken)
    b_rows, b_eps = _rows(killed)
    assert [_deterministic(r) for r in sorted(b_rows, key=lambda r: (r.episode, r.attempt))] == [
        _deterministic(r) for r in a_rows
    ]
    assert sorted(e.episode for e in b_eps) == [0, 1]
    keys = ("num_objects", "objects_removed", "attempts", "cleared", "end_reason")
    a_ep = {e.episode: tuple(getattr(e, k) for k in keys) for e in a_eps}
    b_ep = {e.episode: tuple(getattr(e, k) for k in keys) for e in b_eps}
    assert a_ep == b_ep


def test_existing_run_needs_resume(small_task, tmp_path):
    from hggd_sim.protocol.store import RunDirectoryError

    request = RunRequest(load_task(small_task), load_policy(ORACLE_FAST), 1, 0, tmp_path / "r")
    run(request, progress=False)
    with pytest.raises(RunDirectoryError, match="--resume"):
        run(request, progress=False)


def test_recorded_episode_verifies_and_holds_the_expected_entities(small_task, tmp_path):
    from rerun.chunk import RrdReader

    from hggd_sim.viz import entities as ent

    out = tmp_path / "rec"
    run(RunRequest(load_task(small_task), load_policy(ORACLE_FAST), 1, 1, out, record=True), progress=False)
    path = out / "recordings" / "episode_0000.rrd"
    check = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(path)], capture_output=True, text=True
    )
    assert check.returncode == 0, check.stdout + check.stderr
    paths = {chunk.entity_path for chunk in RrdReader(path).store().stream()}
    for entity in (
        ent.CAMERA,
        ent.CAMERA_RGB,
        ent.CAMERA_DEPTH,
        ent.CLOUD,
        ent.GRASP_PROPOSALS,
        ent.OUTCOME_LOG,
        "world/scene/table",
    ):
        assert "/" + entity in paths, entity
    assert any(p.startswith("/world/robot/ur5e") for p in paths)
    # Body poses were logged over sim time at about 25 Hz, not only once per attempt.
    link = "/world/robot/ur5e\\/wrist_3_link"
    assert sum(c.num_rows for c in RrdReader(path).store().stream() if c.entity_path == link) > 20
