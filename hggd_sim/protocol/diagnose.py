"""Why a run's attempts on one object failed: replay its episodes and judge each attempt.

``hggd-sim diagnose RUN --object NAME`` replays, exactly, every finished episode of the run
in which the policy attempted the object (the run's task, seed and policy, its detector
followed by the stored post-processing pipeline, and torch on the thread count its
``config.json`` records), checks that each replayed grasp is the stored one, and for each
attempt on the object judges, in the state the detector saw:

- ``up``: the world's up direction in the object's frame, i.e. which side it rests on;
- ``labels``: the object's collision-free grasp labels in that state (the dataset's scene
  labels: :func:`hggd_sim.labels.scene_labels.scene_labels`);
- ``candidates``: how many of those labels the detector's raw grasps, before the pipeline,
  cover (:attr:`~hggd_sim.postprocess.wrapped_detector.PostProcessedDetector.last_raw`),
  and ``returned``: how many the pipeline's grasps cover (the offline metrics' cover test,
  2 cm / 0.1);
- ``quality`` and ``free``: the judge's force-closure quality of the executed grasp on the
  true mesh and whether it is free of the true hulls and the table (the offline metrics').

So the cause reads off the row: no labels (the object cannot be taken as it lies), labels
the network never proposes, labels it proposes that the post-processing removes, or an
executed grasp that the judge already calls poor. The judging works on a copy of the
simulation state and does not change the replay.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from hggd_sim.config import lookup_dotted
from hggd_sim.errors import ConfigError, HggdSimError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.protocol.records import AttemptRecord, ChosenGrasp
from hggd_sim.protocol.store import CONFIG_FILE, RunDirectoryError, config_differences, read_finished


class DiagnosisError(HggdSimError):
    """A run that cannot be replayed for diagnosis; the message says why."""


@dataclass(frozen=True)
class AttemptDiagnosis:
    """One attempt on the object, judged in the state its detector saw.

    Attributes:
        episode, attempt: the attempt's indices in the run.
        outcome: its outcome as stored.
        up_in_object: (3,) the world's up direction in the object's frame.
        labels: the object's collision-free grasp labels in that state.
        candidates_covering: labels covered by the detector's raw grasps, before the pipeline.
        returned_covering: labels covered by the detector's returned grasps.
        quality: the judge's force-closure quality of the executed grasp in [0, 1] (None: no
            grasp was executed).
        free: whether the executed grasp is free of the true hulls and the table.
        replayed: whether the replayed grasp equals the stored row's (False: the replay has
            diverged from the run, and this row describes another attempt).
    """

    episode: int
    attempt: int
    outcome: str
    up_in_object: tuple[float, float, float]
    labels: int
    candidates_covering: int
    returned_covering: int
    quality: float | None
    free: bool | None
    replayed: bool


@dataclass
class _Seen:
    """What ``inspect`` saw before one attempt."""

    up: np.ndarray
    labels: Grasps
    candidates: Grasps
    returned: Grasps
    quality: np.ndarray
    free: np.ndarray


def diagnose(
    run_dir: Path, object_name: str, episodes: Iterable[int] | None = None, torch_threads: int = 0
) -> list[AttemptDiagnosis]:
    """Replay the episodes of ``run_dir`` with attempts on ``object_name`` (or only those of
    ``episodes``) and judge every attempt on it (see the module docstring).

    ``torch_threads`` (0: the number the run's config.json records) sets torch's threads for
    a run made before config.json recorded them (an ``experiment --workers 2`` cell on 2
    cores: 1).

    Raises:
        DiagnosisError: the run's task or policy no longer resolve to its stored settings
            (the replay would be another run), or no finished episode attempted the object.
    """
    from hggd_sim.config import from_table
    from hggd_sim.detectors.registry import LATER_POLICY_FIELDS, make_detector, policy_from_table
    from hggd_sim.protocol.episode import EpisodeSetup, run_episode
    from hggd_sim.protocol.run import DERIVED_TASK_FIELDS, run_config
    from hggd_sim.scene.generate import ObjectPool
    from hggd_sim.task import TaskSpec

    try:
        config, _, rows = read_finished(run_dir)
    except RunDirectoryError as e:
        raise DiagnosisError(str(e)) from None
    on_object = sorted({r.episode for r in rows if r.object_name == object_name})
    if episodes is not None:
        chosen = set(episodes)
        on_object = [e for e in on_object if e in chosen]
    if not on_object:
        raise DiagnosisError(f"{run_dir}: no finished episode has an attempt on {object_name!r}")
    # The task and policy are rebuilt from the settings the run stored, not looked up by name.
    source = str(Path(run_dir) / CONFIG_FILE)
    task_table = {k: v for k, v in config.task_settings.items() if k not in DERIVED_TASK_FIELDS}
    # Every stored policy field but those derived from the others: the settings and the
    # pipeline with its cloud, so the replay runs the same stages as the run did.
    derived = ("detector_class", *LATER_POLICY_FIELDS)
    policy_table = {k: v for k, v in config.policy_settings.items() if k not in derived}
    try:
        task = from_table(TaskSpec, task_table, source)
        policy = policy_from_table(policy_table, source)
    except ConfigError as e:
        raise DiagnosisError(
            f"{run_dir}: the run's stored task or policy no longer loads ({e}), so a replay would be "
            "another run"
        ) from None
    threads = torch_threads or int(config.environment.get("torch_threads", 0))
    now = run_config(task, policy, config.seed, worker_threads=threads or None)
    # The environment may differ (another machine): a replay that then diverges is flagged.
    diffs = [d for d in config_differences(config.to_dict(), now) if d.split(".")[0] != "environment"]
    if diffs:
        raise DiagnosisError(
            f"{run_dir}: the run's {diffs[0]} is {lookup_dotted(config.to_dict(), diffs[0])!r}, but its "
            f"task and policy resolve to {lookup_dotted(now.to_dict(), diffs[0])!r} now (rules, code or "
            "checkpoint changed since), so a replay would be another run"
        )
    detector = make_detector(policy, task.gripper_model)
    if threads:
        import torch

        torch.set_num_threads(threads)
    setup = EpisodeSetup(task, policy.name, detector, ObjectPool.from_recipe(task.scene))
    out = []
    for episode in on_object:
        stored = [r for r in rows if r.episode == episode]
        # Only the attempts the run made on the object are judged (labels cost about a second).
        wanted = {r.attempt for r in stored if r.object_name == object_name}
        seen: list[_Seen | None] = []
        replayed: list[AttemptRecord] = []

        def inspect(scene, obs, grasps, seen=seen, wanted=wanted):
            present = [scene.objects[i].name for i in scene.active_indices()]
            judge = len(seen) in wanted and object_name in present
            seen.append(
                _judge(scene, grasps, detector.last_raw, object_name, task.gripper_model) if judge else None
            )

        run_episode(setup, episode, stored[0].episode_seed, replayed.append, inspect=inspect)
        for row, again, state in zip(stored, replayed, seen, strict=False):
            if row.object_name == object_name and state is not None:
                out.append(_diagnosis(row, again, state, task.gripper_model))
    return out


def _judge(scene, returned: Grasps, candidates: Grasps, object_name: str, gripper: GripperModel) -> _Seen:
    """Labels, cover counts and the judge's verdicts for ``gripper``, on a copy of the scene's state."""
    from hggd_sim.labels.offline_metrics import SceneGeometry, antipodal_quality, collision_free
    from hggd_sim.labels.scene_labels import scene_labels

    threads = _torch_threads()
    data = mujoco.MjData(scene.model)
    mujoco.mj_copyData(data, scene.model, scene.data)
    probe = replace(scene, data=data, active=scene.active.copy())
    index = next(i for i, o in enumerate(probe.objects) if o.name == object_name and probe.active[i])
    labels = scene_labels(probe, gripper=gripper)
    labels = labels[labels.object_ids() == index]
    geometry = SceneGeometry.from_scene(probe)
    quality = antipodal_quality(returned, geometry, gripper=gripper) if len(returned) else np.zeros(0)
    free = collision_free(returned, geometry, gripper=gripper) if len(returned) else np.zeros(0, dtype=bool)
    _torch_threads(threads)
    R = probe.object_pose(index)[:3, :3]
    return _Seen(R.T @ np.array([0.0, 0.0, 1.0]), labels, candidates, returned, quality, free)


def _diagnosis(
    row: AttemptRecord, again: AttemptRecord, seen: _Seen, gripper: GripperModel
) -> AttemptDiagnosis:
    from hggd_sim.labels.offline_metrics import first_cover_rank

    def covered(grasps: Grasps) -> int:
        if len(seen.labels) == 0 or len(grasps) == 0:
            return 0
        # Candidates wider than the gripper cover as the clipped grasp the filters would keep.
        clipped = Grasps(grasps.T_world_grasp, np.minimum(grasps.width_m, gripper.max_width_m), grasps.score)
        return int(np.sum(first_cover_rank(seen.labels, clipped) < len(grasps)))

    quality = free = None
    if row.grasp is not None and len(seen.returned):
        i = _index_of(seen.returned, row.grasp)
        if i is not None:
            quality, free = float(seen.quality[i]), bool(seen.free[i])
    return AttemptDiagnosis(
        episode=row.episode,
        attempt=row.attempt,
        outcome=row.outcome.value,
        up_in_object=tuple(float(v) for v in np.round(seen.up, 3)),
        labels=len(seen.labels),
        candidates_covering=covered(seen.candidates),
        returned_covering=covered(seen.returned),
        quality=quality,
        free=free,
        replayed=again.grasp == row.grasp and again.outcome == row.outcome,
    )


def _index_of(grasps: Grasps, chosen: ChosenGrasp) -> int | None:
    """The index of the executed grasp among the returned ones (None: not among them)."""
    T = np.asarray(chosen.T_world_grasp)
    err = np.abs(grasps.T_world_grasp - T).reshape(len(grasps), -1).max(axis=1)
    i = int(np.argmin(err))
    return i if err[i] < 1e-9 else None


def format_diagnosis(rows: list[AttemptDiagnosis]) -> str:
    """One line per attempt, then the attempts per outcome and side resting up."""
    lines = [
        f"{'episode':>7} {'attempt':>7} {'outcome':<11} {'up (object frame)':<22} {'labels':>6} "
        f"{'candidates':>10} {'returned':>8} {'quality':>7} {'free':>5}"
    ]
    for r in rows:
        up = "(" + ", ".join(f"{v:+.2f}" for v in r.up_in_object) + ")"
        quality = "-" if r.quality is None else f"{r.quality:.2f}"
        free = "-" if r.free is None else ("yes" if r.free else "no")
        flag = "" if r.replayed else "  (replay diverged)"
        lines.append(
            f"{r.episode:>7} {r.attempt:>7} {r.outcome:<11} {up:<22} {r.labels:>6} "
            f"{r.candidates_covering:>10} {r.returned_covering:>8} {quality:>7} {free:>5}{flag}"
        )
    failed = [r for r in rows if r.outcome != "success"]
    if failed:
        no_label = sum(r.labels == 0 for r in failed)
        poor = sum(r.quality is not None and r.quality == 0.0 for r in failed)
        dropped = sum(r.labels > 0 and r.candidates_covering > 0 and r.returned_covering == 0 for r in failed)
        lines += [
            "",
            f"{len(failed)} of {len(rows)} attempts failed; of those, {no_label} had no label on "
            f"the object, {dropped} had labels that the candidates covered and the returned grasps "
            f"did not, and {poor} executed a grasp of judged quality 0",
        ]
    diverged = sum(not r.replayed for r in rows)
    if diverged:
        lines.append(
            f"{diverged} rows come from a replay that diverged from the run (other package versions or "
            "torch threads than its config.json records?)"
        )
    return "\n".join(lines)


def _torch_threads(restore: int | None = None) -> int | None:
    """torch's intra-op threads (None without torch); with ``restore``, set them back: the
    label code may change them, and the replay must go on as the run did."""
    import sys

    torch = sys.modules.get("torch")
    if torch is None:
        return None
    if restore is not None:
        torch.set_num_threads(restore)
    return torch.get_num_threads()
