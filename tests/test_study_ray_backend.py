"""The Ray backend: a local Ray run of the tiny experiment equals the one-worker run row for row
(test_study_cells.py shows two workers equal one on the same spec), and resumes like it.
Skipped where Ray is not installed (CI installs it)."""

from __future__ import annotations

import os
import sys

import pytest

from hggd_sim.protocol.records import AttemptRecord, EpisodeRecord
from hggd_sim.study.cells import run_experiment
from hggd_sim.study.ray_backend import RayUnavailable, check_reachable, import_ray, ray_connection
from hggd_sim.study.spec import load_experiment

# the tiny experiment of tests/test_study_cells.py (TASK: conftest's TINY_TASK)
TINY_EXPERIMENT = 'tasks = ["TASK"]\npolicies = ["ORACLE"]\nepisodes = 2\nseed = 5'


@pytest.fixture
def local_ray():
    ray = pytest.importorskip("ray")
    env = {k: os.environ[k] for k in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "HGGD_SIM_CACHE") if k in os.environ}
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
        runtime_env={"env_vars": env},
    )
    yield ray
    ray.shutdown()


def _rows(out):
    """The deterministic fields of every row, in file order (timings left out)."""
    attempts = [AttemptRecord.from_json(x) for x in (out / "attempts.jsonl").read_text().splitlines()]
    episodes = [EpisodeRecord.from_json(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    a = [
        (
            r.episode,
            r.episode_seed,
            r.attempt,
            r.outcome,
            r.object_name,
            r.knocked_off,
            None if r.grasp is None else (r.grasp.T_world_grasp, r.grasp.width_m, r.grasp.score),
        )
        for r in attempts
    ]
    e = [
        (r.episode, r.episode_seed, r.num_objects, r.objects_removed, r.attempts, r.end_reason)
        for r in episodes
    ]
    return a, e


def test_ray_equals_process_pool(tmp_path, local_ray, tiny_experiment):
    spec = load_experiment(tiny_experiment(TINY_EXPERIMENT))
    one = run_experiment(spec, tmp_path / "w1", workers=1, progress=False)
    on_ray = run_experiment(spec, tmp_path / "ray", progress=False, ray_address="local")
    assert local_ray.is_initialized()  # the caller's connection is reused and left open
    w1, wr = (_rows(tmp_path / d / "tiny-oracle-fast") for d in ("w1", "ray"))
    assert len(w1[0]) >= 2 and [e[0] for e in w1[1]] == [0, 1]
    assert wr == w1  # row for row, in the same (episode) order
    s1, sr = (r[0].summary.to_dict() for r in (one, on_ray))
    for key in ("episodes", "attempts", "successes", "outcomes", "objects_removed"):
        assert sr[key] == s1[key], key

    # a killed run lost its last episode row: resuming on Ray reruns that episode only
    out = tmp_path / "ray" / "tiny-oracle-fast"
    episodes = (out / "episodes.jsonl").read_text().splitlines(keepends=True)
    (out / "episodes.jsonl").write_text(episodes[0])
    again = run_experiment(spec, tmp_path / "ray", resume=True, progress=False, ray_address="local")
    assert again[0].summary.episodes == 2 and _rows(out) == w1
    assert (out / "episodes.jsonl").read_text().startswith(episodes[0])


def test_missing_ray_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(RayUnavailable, match=r'pip install -e "\.\[ray\]"'):
        import_ray()
    with pytest.raises(RayUnavailable), ray_connection("local"):
        pass


def test_bad_or_unreachable_address_fails_fast():
    for address in ("127.0.0.1:1", "ray://127.0.0.1:1", "no-port", "host:port"):
        with pytest.raises(RayUnavailable, match=address):
            check_reachable(address)
    check_reachable("local")
    check_reachable("auto")
    pytest.importorskip("ray")
    with pytest.raises(RayUnavailable, match="no Ray cluster answers"), ray_connection("127.0.0.1:1"):
        pass
