"""Experiments: the spec loads and validates; a 2-worker run equals a 1-worker run row for row."""

from __future__ import annotations

import pytest

from hggd_sim.errors import ConfigError
from hggd_sim.paths import REPO_ROOT
from hggd_sim.protocol.records import AttemptRecord, EpisodeRecord
from hggd_sim.protocol.store import RunDirectoryError, episode_seed
from hggd_sim.study.cells import experiment_cells, run_experiment
from hggd_sim.study.spec import load_experiment


def test_spec_loads_and_names_bad_fields(tmp_path, tiny_experiment):
    spec = load_experiment(REPO_ROOT / "experiments" / "compare.toml")
    assert spec.tasks == ("pile", "packed")
    names = ["hggd", "hggd-paper", "hggd-clear", "heatmap-4dof", "antipodal", "random", "oracle"]
    assert spec.policies == tuple(names)
    assert (spec.objects, spec.episodes, spec.seed) == ("ycb-test", 30, 0)
    cells = experiment_cells(spec.with_overrides(tasks=("packed",), episodes=2), tmp_path)
    assert [c.out.name for c in cells] == [f"packed-{n}" for n in names]
    assert all(c.task.scene.objects == "ycb-test" for c in cells)
    for body, field in [
        ('tasks = ["TASK"]\npolicies = []', "policies"),
        ('tasks = ["TASK"]\npolicies = ["oracle"]\nepisodes = 0', "episodes"),
        ('tasks = ["TASK", "TASK"]\npolicies = ["oracle"]', "tasks"),
        ('tasks = ["TASK"]\npolicies = ["oracle"]\nepisode = 3', "episode"),
        ('tasks = ["TASK"]\npolicies = ["oracle"]\n[only]\npile = ["oracle"]', "only.pile"),
        ('tasks = ["TASK"]\npolicies = ["oracle"]\n[only]\n"TASK" = ["random"]', "only.TASK"),
        ('tasks = ["TASK"]\npolicies = ["oracle"]\n[task_episodes]\npile = 3', "task_episodes.pile"),
        ('tasks = ["TASK"]\npolicies = ["oracle"]\n[task_episodes]\n"TASK" = 0', "task_episodes.TASK"),
    ]:
        with pytest.raises(ConfigError) as err:
            load_experiment(tiny_experiment(body))
        assert err.value.field == field.replace("TASK", str(tmp_path / "tiny.toml"))


def test_a_task_can_have_its_own_episode_count(tmp_path):
    spec = load_experiment(REPO_ROOT / "experiments" / "benchmark.toml")
    assert spec.task_episodes and set(spec.task_episodes) <= set(spec.tasks)
    counts = {c.out.name: c.episodes for c in experiment_cells(spec, tmp_path)}
    for name, n in counts.items():
        task = name.split("-")[0]
        assert n == spec.task_episodes.get(task, spec.episodes)
    assert len(set(counts.values())) == 2  # the pile's and the packed's
    # --episodes sets every cell's count, the tasks' own ones included.
    quick = spec.with_overrides(episodes=2)
    assert {c.episodes for c in experiment_cells(quick, tmp_path)} == {2}
    assert quick.task_episodes == {}
    # A task left out by an override takes its own count with it.
    pile_only = spec.with_overrides(tasks=("pile",))
    assert "packed" not in pile_only.task_episodes


def test_only_restricts_a_task_to_some_policies(tmp_path):
    spec = load_experiment(REPO_ROOT / "experiments" / "ablation.toml")
    names = [c.out.name for c in experiment_cells(spec, tmp_path)]
    noisy = [n for n in names if n.startswith("pile-noisy-")]
    assert noisy == ["pile-noisy-hggd-v1", "pile-noisy-hggd-nmg", "pile-noisy-hggd-no-fusion"]
    assert len(names) - len(noisy) == len(spec.policies)  # pile runs every policy
    # Overrides that leave out a restricted task or policy drop the restriction with it.
    quick = spec.with_overrides(
        policies=("policies/ablation/hggd-v1.toml", "policies/ablation/hggd-no-fusion.toml")
    )
    names = [c.out.name for c in experiment_cells(quick, tmp_path)]
    assert names == ["pile-hggd-v1", "pile-hggd-no-fusion", "pile-noisy-hggd-v1", "pile-noisy-hggd-no-fusion"]


def _rows(out):
    attempts = [AttemptRecord.from_json(x) for x in (out / "attempts.jsonl").read_text().splitlines()]
    episodes = [EpisodeRecord.from_json(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    return attempts, episodes


def _deterministic(out):
    attempts, episodes = _rows(out)
    a = sorted(
        (
            r.episode,
            r.episode_seed,
            r.attempt,
            r.outcome,
            r.object_name,
            None if r.grasp is None else (r.grasp.T_world_grasp, r.grasp.width_m),
        )
        for r in attempts
    )
    e = sorted(
        (r.episode, r.episode_seed, r.num_objects, r.objects_removed, r.attempts, r.end_reason)
        for r in episodes
    )
    return a, e


def test_two_workers_equal_one_worker(tmp_path, tiny_experiment):
    spec = load_experiment(tiny_experiment('tasks = ["TASK"]\npolicies = ["ORACLE"]\nepisodes = 2\nseed = 5'))
    one = run_experiment(spec, tmp_path / "w1", workers=1, progress=False)
    two = run_experiment(spec, tmp_path / "w2", workers=2, progress=False)
    a1, e1 = _deterministic(tmp_path / "w1" / "tiny-oracle-fast")
    a2, e2 = _deterministic(tmp_path / "w2" / "tiny-oracle-fast")
    assert [e[0] for e in e1] == [0, 1]
    assert [e[1] for e in e1] == [episode_seed(5, 0), episode_seed(5, 1)]
    assert len(a1) >= 2 and a1 == a2 and e1 == e2
    s1, s2 = one[0].summary.to_dict(), two[0].summary.to_dict()
    for key in ("episodes", "attempts", "successes", "outcomes", "objects_removed"):
        assert s1[key] == s2[key]
    # resuming a finished experiment runs nothing and changes nothing
    again = run_experiment(spec, tmp_path / "w2", workers=2, resume=True, progress=False)
    assert again[0].summary.episodes == 2 and _deterministic(tmp_path / "w2" / "tiny-oracle-fast") == (a2, e2)
    with pytest.raises(RunDirectoryError):
        run_experiment(spec, tmp_path / "w2", workers=2, progress=False)
