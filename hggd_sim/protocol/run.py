"""Run the episodes of one (task, policy, seed) into a run directory, resumably.

Episode ``i`` of a run with seed ``s`` always gets the seed ``episode_seed(s, i)``, so a
resumed run gives exactly what an unbroken one does: finished episodes are kept, the rows
of an interrupted one are dropped and it is run again from its start.
"""

from __future__ import annotations

import hashlib
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hggd_sim.config import to_table
from hggd_sim.detectors.registry import LATER_POLICY_FIELDS, PolicySpec, make_detector, policy_settings_dict
from hggd_sim.grasp.robotiq_2f85 import EARLIER_GEOMETRY
from hggd_sim.objects.decompose import EARLIER_DEFAULTS
from hggd_sim.objects.sets import resolve_objects
from hggd_sim.protocol.episode import EpisodeSetup, run_episode
from hggd_sim.protocol.metrics import Summary
from hggd_sim.protocol.store import UNRECORDED, RunConfig, RunStore, current_environment
from hggd_sim.scene.generate import ObjectPool
from hggd_sim.task import TaskSpec


@dataclass(frozen=True)
class RunRequest:
    """One run: ``episodes`` episodes of ``task`` with ``policy`` from run seed ``seed``."""

    task: TaskSpec
    policy: PolicySpec
    episodes: int
    seed: int
    out: Path
    record: bool = False
    resume: bool = False


def torch_threads(policy: PolicySpec, worker_threads: int | None = None) -> int:
    """The intra-op threads torch runs ``policy``'s detector with, as a run records them.

    0 for a policy whose settings have no ``threads`` field (torch's detectors have one,
    :class:`~hggd_sim.detectors.hggd.detector.HggdSettings`): its results do not depend on
    torch. Otherwise the policy's ``threads`` if nonzero (the detector sets it), else
    ``worker_threads`` (what each worker process of an experiment sets), else the number
    torch uses in this process, which runs the episodes (torch is imported for it, as the
    detector is about to).
    """
    threads = getattr(policy.settings, "threads", None)
    if isinstance(threads, bool) or not isinstance(threads, int):
        return 0
    if threads > 0:
        return threads
    if worker_threads is not None:
        return worker_threads
    import torch

    return torch.get_num_threads()


def policy_compute(policy: PolicySpec) -> dict:
    """What the policy's ``device``, ``precision`` and ``runtime`` resolve to on this machine
    (its settings' ``resolved_compute()``), or {} for a policy without them."""
    resolved = getattr(policy.settings, "resolved_compute", None)
    return resolved() if callable(resolved) else {}


def describe_compute(config: RunConfig) -> str:
    """One line for a run's start: the CPU and what the policy computes with."""
    env = config.environment
    compute = env.get("compute")
    how = f"{compute['precision']} on {compute['device']} with {compute['runtime']}, " if compute else ""
    threads = env.get("torch_threads", 0)
    return f"{config.policy}: {how}{threads} torch threads; CPU: {env.get('cpu', 'unknown')}"


#: What :func:`run_config` adds to a run's task settings beyond the task's own fields: derived
#: from the task, and left out where a stored run's task is rebuilt.
DERIVED_TASK_FIELDS = ("gripper", "objects_digest")


def run_config(task: TaskSpec, policy: PolicySpec, seed: int, worker_threads: int | None = None) -> RunConfig:
    """The run's config; its task settings name the task's gripper model by its
    :attr:`~hggd_sim.grasp.gripper.GripperModel.digest` (``gripper``), which is code,
    not a setting, so that a run made with other gripper boxes is not resumed; its
    ``environment`` holds the package versions and :func:`torch_threads` (``worker_threads``:
    the torch threads each worker process sets, None where this process runs the episodes).
    Its task settings also hold ``objects_digest`` (:func:`objects_digest`), so that a run is
    not resumed once its object set names other objects. Its ``earlier_values`` are
    :func:`earlier_values`."""
    settings = to_table(task)
    settings.pop("source", None)
    settings["gripper"] = task.gripper_model.digest
    settings["objects_digest"] = objects_digest(task.scene.objects)
    return RunConfig(
        task=task.name,
        policy=policy.name,
        seed=seed,
        task_settings=settings,
        policy_settings=policy_settings_dict(policy),
        environment=current_environment(torch_threads(policy, worker_threads), policy_compute(policy)),
        earlier_values=earlier_values(),
    )


def objects_digest(spec: str) -> str:
    """sha256 of the sorted names of the objects the set spec resolves to: which objects a
    run draws from (a set's membership can change, as ``ycb-train``'s did when ``ycb-val``
    was taken out of it). Names, not paths, so a mesh folder may move."""
    names = sorted(s.name for s in resolve_objects(spec))
    return hashlib.sha256("\n".join(names).encode()).hexdigest()[:16]


def earlier_values() -> dict[str, Any]:
    """The settings' fields that runs were once made without, each with the value such a run
    had (:attr:`~hggd_sim.protocol.store.RunConfig.earlier_values`): the gripper model (the
    2F-85 with one box per follower link), CoACD's preprocess mode ("auto", the earlier
    decomposition default), the objects' digest (not known: compared without it) and the
    policy's :data:`~hggd_sim.detectors.registry.LATER_POLICY_FIELDS` (compared without them)."""
    return {
        "task_settings.gripper": EARLIER_GEOMETRY,
        "task_settings.objects_digest": UNRECORDED,
        "task_settings.scene.decomposition.preprocess_mode": EARLIER_DEFAULTS.preprocess_mode,
        **{f"policy_settings.{name}": UNRECORDED for name in LATER_POLICY_FIELDS},
    }


def run(request: RunRequest, progress: bool = True) -> Summary:
    """Run (or resume) every episode not yet finished, then write ``summary.json``."""
    from tqdm import tqdm

    out = Path(request.out)
    config = run_config(request.task, request.policy, request.seed)
    if progress:
        print(describe_compute(config), file=sys.stderr)
    with RunStore.open(out, config, resume=request.resume) as store:
        todo = store.remaining(request.episodes)
        setup = EpisodeSetup(
            request.task,
            request.policy.name,
            make_detector(request.policy, request.task.gripper_model),
            ObjectPool.from_recipe(request.task.scene),
        )
        bar = tqdm(
            total=request.episodes,
            initial=request.episodes - len(todo),
            unit="episode",
            desc=f"{request.task.name}/{request.policy.name}",
            disable=not progress,
        )
        for episode in todo:
            recording = str(store.recording_path(episode)) if request.record else None
            if recording is not None:
                Path(recording).parent.mkdir(parents=True, exist_ok=True)
            record = run_episode(setup, episode, store.episode_seed(episode), store.append_attempt, recording)
            store.append_episode(record)
            summary = store.write_summary()
            bar.set_postfix_str(_postfix(summary))
            bar.update(1)
        bar.close()
        return store.write_summary()


def _postfix(summary: Summary) -> str:
    d = summary.to_dict()
    gsr = d.get("grasp_success_rate")
    return f"success {gsr:.0%}" if gsr is not None else ""


def format_summary(summary: Summary) -> str:
    """The summary table printed at the end of ``hggd-sim run``."""
    d = summary.to_dict()

    def pct(key: str) -> str:
        v = d.get(key)
        return "-" if v is None else f"{100 * v:.1f} %"

    ci = d.get("grasp_success_rate_ci95")
    ci_text = f" (95 % CI {100 * ci[0]:.1f}-{100 * ci[1]:.1f})" if ci else ""
    lines = [
        f"task {d['task']}  policy {d['policy']}  seed {d['seed']}",
        f"  episodes            {d['episodes']}",
        f"  attempts            {d['attempts']}",
        f"  grasp success rate  {pct('grasp_success_rate')}{ci_text}",
        f"  completion rate     {pct('completion_rate')}",
        f"  declutter rate      {pct('declutter_rate')}",
        "  outcomes            " + ", ".join(f"{k} {v}" for k, v in d["outcomes"].items() if v),
    ]
    return "\n".join(lines)
