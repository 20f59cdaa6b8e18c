"""The run directory: append-only rows, resume after a kill, config checks, episode seeds."""

from __future__ import annotations

import json

import numpy as np
import pytest

import hggd_sim
from hggd_sim.errors import ConfigError
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.records import (
    AttemptRecord,
    ChosenGrasp,
    EndReason,
    EpisodeRecord,
    RecordError,
)
from hggd_sim.protocol.run import earlier_values
from hggd_sim.protocol.store import (
    ATTEMPTS_FILE,
    EPISODES_FILE,
    PROTOCOL_VERSION,
    SUMMARY_FILE,
    RunConfig,
    RunConfigMismatch,
    RunDirectoryError,
    RunStore,
    episode_rng,
    episode_seed,
)

N_EPISODES = 6
CONFIG = RunConfig("pile", "antipodal", 0, {"num_objects": 5, "layout": "pile"}, {"top_k": 20})
FAILURES = (Outcome.EMPTY, Outcome.SLIPPED, Outcome.COLLISION)


def fake_episode(run_seed: int, index: int) -> tuple[list[AttemptRecord], EpisodeRecord]:
    """A deterministic stand-in for a clutter-clearing episode: everything from its seed.

    Each attempt removes at most one object, so every episode has at least 3 attempts.
    """
    seed = episode_seed(run_seed, index)
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 6))
    on_table = list(range(n))
    attempts: list[AttemptRecord] = []
    removed = knocked = failures = 0
    end = EndReason.MAX_ATTEMPTS
    for k in range(8):
        target = on_table[int(rng.integers(len(on_table)))]
        outcome = Outcome.SUCCESS if rng.random() < 0.6 else FAILURES[int(rng.integers(3))]
        knocked_names: list[str] = []
        if outcome is Outcome.SUCCESS:
            on_table.remove(target)
            removed += 1
            failures = 0
        else:
            failures += 1
            if outcome is Outcome.COLLISION and len(on_table) > 1:
                other = next(i for i in on_table if i != target)
                on_table.remove(other)
                knocked += 1
                knocked_names.append(f"obj_{other}")
        T = np.eye(4)
        T[:3, 3] = rng.uniform(-0.1, 0.1, size=3)
        attempts.append(
            AttemptRecord(
                episode=index,
                episode_seed=seed,
                attempt=k,
                grasp=ChosenGrasp(T, float(rng.uniform(0.01, 0.08)), float(rng.random())),
                outcome=outcome,
                object_index=target,
                object_name=f"obj_{target}",
                knocked_off=tuple(knocked_names),
                perception_s=float(rng.uniform(0.05, 0.2)),
                planning_s=float(rng.uniform(0.001, 0.01)),
                execution_s=float(rng.uniform(2.0, 6.0)),
            )
        )
        if not on_table:
            end = EndReason.CLEARED
            break
        if failures == 3:
            end = EndReason.CONSECUTIVE_FAILURES
            break
    episode = EpisodeRecord(
        episode=index,
        episode_seed=seed,
        task=CONFIG.task,
        policy=CONFIG.policy,
        num_objects=n,
        objects_removed=removed,
        attempts=len(attempts),
        cleared=end is EndReason.CLEARED,
        end_reason=end,
        knocked_off=knocked,
        wall_s=float(rng.uniform(10.0, 60.0)),
    )
    return attempts, episode


def run_episode(store: RunStore, index: int) -> None:
    attempts, episode = fake_episode(store.config.seed, index)
    for a in attempts:
        store.append_attempt(a)
    store.append_episode(episode)
    store.write_summary()


def unbroken_run(tmp_path):
    out = tmp_path / "unbroken"
    with RunStore.open(out, CONFIG) as store:
        for i in store.remaining(N_EPISODES):
            run_episode(store, i)
    return out


def files(out):
    return {name: (out / name).read_bytes() for name in (ATTEMPTS_FILE, EPISODES_FILE)}


def test_episode_seeds_are_reproducible_and_distinct():
    # A golden value: changing the derivation changes every published run.
    assert episode_seed(0, 0) == episode_seed(0, 0) == 4334430513956379144
    seeds = {episode_seed(s, i) for s in (0, 1, 2) for i in range(50)}
    assert len(seeds) == 150  # seed 0 is a seed like any other, distinct from 1 and 2
    assert all(0 <= s < 2**63 for s in seeds)
    assert episode_seed(0, 1) != episode_seed(1, 0)
    # the recorded int seed alone reproduces the episode's generator
    a = episode_rng(0, 3).random(4)
    b = np.random.default_rng(episode_seed(0, 3)).random(4)
    np.testing.assert_array_equal(a, b)
    assert episode_seed(0, 5) == int(
        np.random.SeedSequence(0).spawn(6)[5].generate_state(1, np.uint64)[0] >> np.uint64(1)
    )
    with pytest.raises(ValueError, match="run_seed"):
        episode_seed(-1, 0)
    with pytest.raises(ValueError, match="index"):
        episode_seed(0, True)


def test_new_run_directory_layout(tmp_path):
    out = unbroken_run(tmp_path)
    config = json.loads((out / "config.json").read_text())
    assert config == {
        "task": "pile",
        "policy": "antipodal",
        "seed": 0,
        "task_settings": {"num_objects": 5, "layout": "pile"},
        "policy_settings": {"top_k": 20},
        "protocol": PROTOCOL_VERSION,
    }
    episodes = [json.loads(x) for x in (out / EPISODES_FILE).read_text().splitlines()]
    assert [e["episode"] for e in episodes] == list(range(N_EPISODES))
    attempts = [json.loads(x) for x in (out / ATTEMPTS_FILE).read_text().splitlines()]
    assert len(attempts) == sum(e["attempts"] for e in episodes)
    summary = json.loads((out / SUMMARY_FILE).read_text())
    assert summary["episodes"] == N_EPISODES and summary["seed"] == 0
    successes = sum(a["outcome"] == "success" for a in attempts)
    assert summary["grasp_success_rate"] == pytest.approx(successes / len(attempts))
    assert sorted(p.name for p in out.iterdir()) == [
        ATTEMPTS_FILE,
        "config.json",
        EPISODES_FILE,
        SUMMARY_FILE,
    ]  # no temporary files left behind


@pytest.mark.parametrize("kill", ["mid_attempt", "attempt_without_newline", "mid_episode_row"])
def test_killed_run_resumes_to_the_unbroken_rows(tmp_path, kill):
    expected = files(unbroken_run(tmp_path))
    out = tmp_path / "broken"
    killed_episode = 3
    with RunStore.open(out, CONFIG) as store:
        for i in range(killed_episode):
            run_episode(store, i)
        attempts, episode = fake_episode(CONFIG.seed, killed_episode)
        assert len(attempts) >= 3
        for a in attempts[: 2 if kill != "mid_episode_row" else len(attempts)]:
            store.append_attempt(a)
    if kill == "mid_attempt":
        target, tail = ATTEMPTS_FILE, attempts[2].to_json()[:37]
    elif kill == "attempt_without_newline":
        target, tail = ATTEMPTS_FILE, attempts[2].to_json()
    else:
        target, tail = EPISODES_FILE, episode.to_json()[:-5]
    with open(out / target, "ab") as f:
        f.write(tail.encode())

    with RunStore.open(out, CONFIG) as store:
        rec = store.recovery
        assert rec.resumed and rec.finished == (0, 1, 2)
        assert rec.dropped_partial_lines == 1
        assert rec.dropped_attempt_rows == (2 if kill != "mid_episode_row" else len(attempts))
        assert store.remaining(N_EPISODES) == [3, 4, 5]
        # the files on disk already hold only the finished episodes' rows
        on_disk = [AttemptRecord.from_json(x) for x in (out / ATTEMPTS_FILE).read_text().splitlines()]
        assert {a.episode for a in on_disk} == {0, 1, 2}
        for i in store.remaining(N_EPISODES):
            run_episode(store, i)
    assert files(out) == expected
    rows = [json.loads(x) for x in (out / ATTEMPTS_FILE).read_text().splitlines()]
    keys = [(r["episode"], r["attempt"]) for r in rows]
    assert len(keys) == len(set(keys))
    assert (out / SUMMARY_FILE).read_text() == (tmp_path / "unbroken" / SUMMARY_FILE).read_text()


def test_resume_of_a_clean_run_changes_nothing(tmp_path):
    out = unbroken_run(tmp_path)
    before = files(out)
    with RunStore.open(out, CONFIG) as store:
        assert store.recovery.dropped_attempt_rows == store.recovery.dropped_partial_lines == 0
        assert store.remaining(N_EPISODES) == []
        assert store.remaining(N_EPISODES + 2) == [N_EPISODES, N_EPISODES + 1]
        assert len(store.episodes) == N_EPISODES
    assert files(out) == before


@pytest.mark.parametrize(
    "config, field",
    [
        (RunConfig("pile", "antipodal", 1, CONFIG.task_settings, CONFIG.policy_settings), "seed"),
        (RunConfig("packed", "antipodal", 0, CONFIG.task_settings, CONFIG.policy_settings), "task"),
        (
            RunConfig("pile", "antipodal", 0, {"num_objects": 8, "layout": "pile"}, {"top_k": 20}),
            "task_settings.num_objects",
        ),
        (
            RunConfig("pile", "antipodal", 0, CONFIG.task_settings, {"top_k": 20, "nms": True}),
            "policy_settings.nms",
        ),
    ],
)
def test_resume_with_another_config_is_refused(tmp_path, config, field):
    out = tmp_path / "run"
    RunStore.open(out, CONFIG).close()
    with pytest.raises(RunConfigMismatch) as err:
        RunStore.open(out, config)
    assert err.value.field == field
    assert f"field '{field}'" in str(err.value) and "config.json" in str(err.value)
    assert isinstance(err.value, ConfigError)


def test_mismatch_message_shows_both_values(tmp_path):
    out = tmp_path / "run"
    RunStore.open(out, CONFIG).close()
    other = RunConfig("pile", "antipodal", 0, {"num_objects": 8, "layout": "pile"}, {"top_k": 20})
    with pytest.raises(RunConfigMismatch, match="stored 5, requested 8"):
        RunStore.open(out, other)


def test_a_run_with_other_weights_is_not_resumed_unless_made_before_the_field(tmp_path):
    out = tmp_path / "run"
    earlier = earlier_values()
    ours = RunConfig("pile", "hggd", 0, CONFIG.task_settings, {"settings": {}, "checkpoint_sha256": "ab"})
    RunStore.open(out, ours).close()
    policy = {"settings": {}, "checkpoint_sha256": "cd"}
    retrained = RunConfig("pile", "hggd", 0, CONFIG.task_settings, policy, earlier_values=earlier)
    with pytest.raises(RunConfigMismatch, match="stored 'ab', requested 'cd'") as err:
        RunStore.open(out, retrained)
    assert err.value.field == "policy_settings.checkpoint_sha256"
    stored = json.loads((out / "config.json").read_text())
    del stored["policy_settings"]["checkpoint_sha256"]  # as written before the field existed
    (out / "config.json").write_text(json.dumps(stored))
    RunStore.open(out, retrained).close()  # resumes as it did then
    other = RunConfig(
        "pile", "hggd", 0, CONFIG.task_settings, {**policy, "settings": {"k": 1}}, earlier_values=earlier
    )
    with pytest.raises(RunConfigMismatch) as err:  # the other fields are still compared
        RunStore.open(out, other)
    assert err.value.field == "policy_settings.settings.k"


def test_a_run_made_before_a_switch_resumes_only_with_the_value_its_maker_names(tmp_path):
    out = tmp_path / "run"
    earlier = {"policy_settings.settings.switch": False}

    def config(known=earlier, **settings):
        return RunConfig(
            "pile", "some-policy", 0, CONFIG.task_settings, {"settings": settings}, earlier_values=known
        )

    RunStore.open(out, config(band_m=0.015)).close()  # as made before the field existed
    RunStore.open(out, config(band_m=0.015, switch=False)).close()
    with pytest.raises(RunConfigMismatch, match="stored False, requested True") as err:
        RunStore.open(out, config(band_m=0.015, switch=True))
    assert err.value.field == "policy_settings.settings.switch"
    # The store itself knows no policy's fields: without the maker's earlier value, refused.
    with pytest.raises(RunConfigMismatch, match="stored '<absent>', requested False"):
        RunStore.open(out, config({}, band_m=0.015, switch=False))
    with pytest.raises(ConfigError, match="earlier_values"):
        config({"settings.switch": False})


def test_the_store_knows_no_detector_fields():
    from hggd_sim.protocol import store

    assert set(store.STORE_EARLIER_VALUES) == {
        "environment",
        "environment.compute",
        "environment.cpu",
        "environment.hggd_sim",
    }
    assert "policy_settings.checkpoint_sha256" in earlier_values()


def test_a_run_made_before_the_preprocess_mode_was_recorded_resumes_only_with_auto(tmp_path):
    out = tmp_path / "run"

    def config(**decomposition):
        task = {"scene": {"decomposition": {"threshold": 0.08, **decomposition}}}
        return RunConfig("pile", "hggd", 0, task, {"settings": {}}, earlier_values=earlier_values())

    RunStore.open(out, config()).close()  # as made before the field existed
    RunStore.open(out, config(preprocess_mode="auto")).close()
    with pytest.raises(RunConfigMismatch, match="stored 'auto', requested 'off'") as err:
        RunStore.open(out, config(preprocess_mode="off"))
    assert err.value.field == "task_settings.scene.decomposition.preprocess_mode"


def test_a_run_made_with_other_gripper_boxes_is_not_resumed(tmp_path):
    from hggd_sim.detectors.registry import load_policy
    from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
    from hggd_sim.protocol.run import run_config
    from hggd_sim.task import load_task

    out = tmp_path / "run"
    config = run_config(load_task("pile"), load_policy("random"), 0)
    assert config.task_settings["gripper"] == ROBOTIQ_2F85.digest
    RunStore.open(out, config).close()
    RunStore.open(out, config).close()  # the same gripper: resumes
    stored = json.loads((out / "config.json").read_text())
    del stored["task_settings"]["gripper"]  # as written before the field existed
    (out / "config.json").write_text(json.dumps(stored))
    with pytest.raises(RunConfigMismatch, match="stored 'one follower box") as err:
        RunStore.open(out, config)
    assert err.value.field == "task_settings.gripper"


def test_a_run_is_not_resumed_once_its_object_set_names_other_objects(tmp_path, monkeypatch):
    from hggd_sim.detectors.registry import load_policy
    from hggd_sim.objects import sets
    from hggd_sim.protocol import run as run_module
    from hggd_sim.task import load_task

    out = tmp_path / "run"
    task, policy = load_task("pile").with_objects("ycb-test"), load_policy("random")
    config = run_module.run_config(task, policy, 0)
    assert config.task_settings["objects_digest"] == run_module.objects_digest("ycb-test")
    assert run_module.objects_digest("ycb-test") != run_module.objects_digest("ycb-train")
    RunStore.open(out, config).close()
    RunStore.open(out, run_module.run_config(task, policy, 0)).close()  # the same objects: resumes
    one_less = sets.resolve_objects("ycb-test")[1:]
    monkeypatch.setattr(run_module, "resolve_objects", lambda spec: one_less)
    with pytest.raises(RunConfigMismatch) as err:
        RunStore.open(out, run_module.run_config(task, policy, 0))
    assert err.value.field == "task_settings.objects_digest"
    stored = json.loads((out / "config.json").read_text())
    del stored["task_settings"]["objects_digest"]  # as written before the field existed
    (out / "config.json").write_text(json.dumps(stored))
    RunStore.open(out, run_module.run_config(task, policy, 0)).close()


def test_a_run_made_under_older_episode_rules_is_not_resumed(tmp_path):
    out = tmp_path / "run"
    RunStore.open(out, CONFIG).close()
    stored = json.loads((out / "config.json").read_text())
    del stored["protocol"]  # as written before the field existed: version 1
    (out / "config.json").write_text(json.dumps(stored))
    assert RunConfig.from_dict(stored).protocol == 1
    with pytest.raises(RunConfigMismatch, match="rules version 1 .* version 2") as err:
        RunStore.open(out, CONFIG)
    assert err.value.field == "protocol"
    other = RunConfig("pile", "antipodal", 0, CONFIG.task_settings, {"top_k": 5})  # sorts before it
    with pytest.raises(RunConfigMismatch, match="rules version 1") as err:
        RunStore.open(out, other)
    assert err.value.field == "protocol"
    RunStore.open(out, RunConfig(**{**CONFIG.to_dict(), "protocol": 1})).close()  # same rules: resumes
    with pytest.raises(ConfigError, match="protocol"):
        RunConfig("pile", "antipodal", 0, protocol=0)


def test_a_new_run_records_its_environment(tmp_path):
    import platform

    import mujoco

    from hggd_sim.detectors.registry import load_policy
    from hggd_sim.protocol.run import run_config
    from hggd_sim.task import load_task

    out = tmp_path / "run"
    RunStore.open(out, run_config(load_task("pile"), load_policy("random"), 0)).close()
    env = json.loads((out / "config.json").read_text())["environment"]
    assert env["mujoco"] == mujoco.__version__ and env["python"] == platform.python_version()
    assert {"mink", "numpy", "scipy", "torch"} <= set(env) and env["numpy"] == np.__version__
    assert env["torch_threads"] == 0  # the random policy does not use torch
    assert env["hggd_sim"].startswith(hggd_sim.__version__)
    assert RunConfig.from_dict(json.loads((out / "config.json").read_text())).environment == env
    # Another commit of the code alone does not block a resume.
    later = RunConfig.from_dict(json.loads((out / "config.json").read_text()))
    later.environment["hggd_sim"] = "9.9.9+g0123456789ab"
    RunStore.open(out, later).close()


def test_the_code_revision_names_the_commit_of_a_checkout(tmp_path):
    import shutil
    import subprocess

    from hggd_sim.machine import code_revision

    assert code_revision(str(tmp_path)) == hggd_sim.__version__  # not a checkout: the version alone
    if shutil.which("git") is None:
        pytest.skip("no git on this machine")

    def git(*args):
        return subprocess.run(["git", "-C", str(tmp_path), *args], capture_output=True, text=True, check=True)

    git("init", "-q")
    (tmp_path / "a.txt").write_text("a")
    git("add", "a.txt")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "a")
    head = git("rev-parse", "--short=12", "HEAD").stdout.strip()
    code_revision.cache_clear()
    assert code_revision(str(tmp_path)) == f"{hggd_sim.__version__}+g{head}"
    (tmp_path / "a.txt").write_text("b")
    code_revision.cache_clear()
    assert code_revision(str(tmp_path)) == f"{hggd_sim.__version__}+g{head}.dirty"
    code_revision.cache_clear()


def test_torch_threads_are_the_policys_then_the_workers_then_torchs(tmp_path):
    from dataclasses import replace

    import torch

    from hggd_sim.detectors.registry import load_policy
    from hggd_sim.protocol.run import run_config, torch_threads
    from hggd_sim.task import load_task

    hggd = load_policy("hggd")
    assert torch_threads(hggd) == torch.get_num_threads()  # hggd-sim run: this process's torch
    assert torch_threads(hggd, worker_threads=1) == 1  # an experiment's workers: their share
    pinned = replace(hggd, settings=replace(hggd.settings, threads=3))
    assert torch_threads(pinned) == torch_threads(pinned, worker_threads=1) == 3  # the setting wins
    assert torch_threads(load_policy("antipodal"), worker_threads=4) == 0
    config = run_config(load_task("pile"), hggd, 0, worker_threads=1)
    assert config.environment["torch_threads"] == 1
    assert config.environment["torch"] == torch.__version__


def test_a_run_made_with_other_versions_is_not_resumed(tmp_path):
    from hggd_sim.protocol.store import current_environment

    out = tmp_path / "run"
    ours = RunConfig(**{**CONFIG.to_dict(), "environment": current_environment(0)})
    RunStore.open(out, ours).close()
    RunStore.open(out, ours).close()  # the same versions: resumes
    other = {**ours.environment, "mujoco": "4.1.0"}
    with pytest.raises(RunConfigMismatch) as err:
        RunStore.open(out, RunConfig(**{**CONFIG.to_dict(), "environment": other}))
    assert err.value.field == "environment.mujoco"
    message = str(err.value)
    assert "field 'environment.mujoco'" in message and "do not mix" in message
    assert f"stored {ours.environment['mujoco']!r}, requested '4.1.0'" in message
    threads = {**ours.environment, "torch_threads": 2}
    with pytest.raises(RunConfigMismatch, match="stored 0, requested 2") as err:
        RunStore.open(out, RunConfig(**{**CONFIG.to_dict(), "environment": threads}))
    assert err.value.field == "environment.torch_threads"
    # A settings difference is named before the environment's.
    both = RunConfig(**{**CONFIG.to_dict(), "seed": 3, "environment": other})
    with pytest.raises(RunConfigMismatch, match="also differs: environment.mujoco") as err:
        RunStore.open(out, both)
    assert err.value.field == "seed"


def test_a_run_made_before_the_environment_was_recorded_resumes(tmp_path):
    from hggd_sim.protocol.store import current_environment

    out = unbroken_run(tmp_path)
    stored = json.loads((out / "config.json").read_text())
    assert "environment" not in stored  # as every committed cell's config.json
    old = RunConfig.from_dict(stored)
    assert old.environment == {} and old.to_dict() == stored
    ours = RunConfig(**{**CONFIG.to_dict(), "environment": current_environment(0)})
    with RunStore.open(out, ours) as store:  # any versions: which ones made it is not known
        assert store.recovery.resumed and len(store.recovery.finished) == N_EPISODES
    assert json.loads((out / "config.json").read_text()) == stored  # left as it was
    other = RunConfig(**{**ours.to_dict(), "seed": 1})
    with pytest.raises(RunConfigMismatch) as err:  # the other fields are still compared
        RunStore.open(out, other)
    assert err.value.field == "seed"


def test_a_foreign_directory_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(RunDirectoryError, match="notes.txt"):
        RunStore.open(tmp_path, CONFIG)
    empty = tmp_path / "empty"
    empty.mkdir()
    RunStore.open(empty, CONFIG).close()  # an existing empty folder is fine


def test_a_corrupt_row_that_is_not_the_last_raises(tmp_path):
    out = unbroken_run(tmp_path)
    lines = (out / ATTEMPTS_FILE).read_text().splitlines(keepends=True)
    lines[2] = '{"episode": 0, "broken\n'
    (out / ATTEMPTS_FILE).write_text("".join(lines))
    with pytest.raises(RecordError, match=r"attempts.jsonl:3: unreadable row"):
        RunStore.open(out, CONFIG)


def test_append_checks(tmp_path):
    with RunStore.open(tmp_path / "run", CONFIG) as store:
        attempts, episode = fake_episode(CONFIG.seed, 0)
        with pytest.raises(RecordError, match="attempt 1 appended, expected 0"):
            store.append_attempt(attempts[1])
        other_seed = fake_episode(7, 0)[0][0]
        with pytest.raises(RecordError, match="episode_seed"):
            store.append_attempt(other_seed)
        for a in attempts[:-1]:
            store.append_attempt(a)
        with pytest.raises(RecordError, match="attempts"):
            store.append_episode(episode)
        store.append_attempt(attempts[-1])
        store.append_episode(episode)
        assert store.is_finished(0)
        with pytest.raises(RecordError, match="already finished"):
            store.append_episode(episode)
        with pytest.raises(RecordError, match="already finished"):
            store.append_attempt(attempts[0])
        assert store.recording_path(7) == tmp_path / "run" / "recordings" / "episode_0007.rrd"
        assert store.recording_path(7).parent.is_dir()


def test_run_config_validation():
    with pytest.raises(ConfigError, match="field 'seed'"):
        RunConfig("pile", "oracle", -3)
    with pytest.raises(ConfigError, match="field 'task_settings'"):
        RunConfig("pile", "oracle", 0, {"bad": object()})
    c = RunConfig("pile", "oracle", np.int64(0), {"size": (1, 2)})
    assert c.seed == 0 and type(c.seed) is int and c.task_settings == {"size": [1, 2]}
    assert RunConfig.from_dict(c.to_dict()) == c
    with pytest.raises(ConfigError, match="field 'policy_settings': missing"):
        RunConfig.from_dict({"task": "pile", "policy": "oracle", "seed": 0, "task_settings": {}})
    with pytest.raises(ConfigError, match="field 'colour': unknown field"):
        RunConfig.from_dict({**c.to_dict(), "colour": "red"})
    with pytest.raises(ConfigError, match="field 'environment': must be a mapping"):
        RunConfig("pile", "oracle", 0, environment=["mujoco"])
    e = RunConfig("pile", "oracle", 0, environment={"mujoco": "4.0.1", "torch_threads": 0})
    assert RunConfig.from_dict(e.to_dict()) == e and e.to_dict()["environment"]["mujoco"] == "4.0.1"
