"""One clutter-clearing episode as a state machine: build the scene, then one attempt per step.

The rules follow the seed paper's robot experiments: attempts go on until the table is
clear, the policy proposes no grasp, or ``max_attempts`` attempts are used (and, as an
option of the task, VGN's stop after ``max_consecutive_failures`` failures in a row). A
``sim_error`` ends the episode. Every attempt gets exactly one outcome. An object that
leaves the table during an attempt, or while the arm returns home after it, is knocked off
by that attempt (episode rules version 2, ``PROTOCOL_VERSION`` in the store).

:func:`hggd_sim.protocol.episode.run_episode` (``hggd-sim run``) and the environments of
:mod:`hggd_sim.env` both drive an :class:`EpisodeStepper`, so they apply the same rules.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hggd_sim.errors import HggdSimError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.protocol import success
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.records import AttemptRecord, ChosenGrasp, EndReason, EpisodeRecord
from hggd_sim.protocol.success import SuccessRule, Verdict
from hggd_sim.render.observation import Observation
from hggd_sim.render.observer import Observer
from hggd_sim.robot.execute import ExecutionOptions, GraspExecutor
from hggd_sim.robot.measurement import AttemptMeasurement
from hggd_sim.robot.reset import return_home
from hggd_sim.robot.state_checks import on_table
from hggd_sim.scene.generate import ObjectPool, build_scene
from hggd_sim.task import TaskSpec


class EpisodeOverError(HggdSimError):
    """An attempt was asked of an episode that has already ended."""


def execution_options(task: TaskSpec) -> ExecutionOptions:
    """The executor's options for the task's success rule (lift height, hold time)."""
    return success.execution_options(SuccessRule.from_episode(task.episode))


def off_table(data: mujoco.MjData, active: np.ndarray, executor: GraspExecutor) -> list[int]:
    """Indices of the ``active`` objects whose centre has left the table (:func:`on_table`)."""
    present = on_table(data, executor.handles, executor.options.workspace)
    return [int(i) for i in np.flatnonzero(np.asarray(active, dtype=bool) & ~present)]


@dataclass(frozen=True)
class AttemptStep:
    """One attempt as it ran: the row written to ``attempts.jsonl``, the executor's
    measurement (``execution.rise_m``, ``execution.sim_time_s``, ...) and its verdict under
    the task's success rule."""

    record: AttemptRecord
    execution: AttemptMeasurement
    verdict: Verdict


class EpisodeStepper:
    """The live state of one episode: its scene, camera, executor and counters.

    The scene seed is the episode seed; the depth noise and the detector draw from their
    own streams spawned from it (``noise_rng``, ``detect_rng``; ``record_seq`` seeds the
    recording's point subsets), so an episode replays exactly on one machine.

    Drive it as ``while not stepper.done: stepper.attempt(grasps_for(stepper.observe()))``,
    then :meth:`result`; close it (or use it as a context manager) to free the renderer.
    """

    def __init__(self, task: TaskSpec, pool: ObjectPool, episode: int, episode_seed: int) -> None:
        self.gripper = task.gripper_model
        self.task, self.episode, self.episode_seed = task, episode, episode_seed
        self.scene = build_scene(task.scene, episode_seed, pool, gripper=self.gripper)
        noise_seq, detect_seq, self.record_seq = np.random.SeedSequence([episode_seed, 1]).spawn(3)
        self.noise_rng = np.random.default_rng(noise_seq)
        self.detect_rng = np.random.default_rng(detect_seq)
        self.rule = SuccessRule.from_episode(task.episode)
        self.executor = GraspExecutor(
            self.scene.model, self.scene.robot, success.execution_options(self.rule), self.gripper
        )
        self.observer = Observer(self.scene)
        self.num_objects = int(self.scene.active.sum())
        self.attempts = self.removed = self.knocked = self.failures = self.successes = self.executed = 0
        self._stopped: EndReason | None = None

    @property
    def end_reason(self) -> EndReason | None:
        """Why the episode ended, or None while it goes on."""
        if self._stopped is not None:
            return self._stopped
        if self.scene.active.any():
            return EndReason.MAX_ATTEMPTS if self.attempts >= self.task.episode.max_attempts else None
        return EndReason.CLEARED if self.knocked == 0 else EndReason.EMPTIED

    @property
    def done(self) -> bool:
        return self.end_reason is not None

    def observe(self, segmentation: bool = False) -> Observation:
        """The camera's observation of the current state (depth noise from ``noise_rng``)."""
        return self.observer.observe(self.noise_rng, segmentation=segmentation)

    def attempt(self, grasps: Grasps, perception_s: float) -> AttemptStep:
        """Execute the first executable grasp of ``grasps`` (ranked best first; empty is
        ``no_grasp``), apply its outcome to the scene and the counters, and return its row.

        ``perception_s``: wall seconds the policy took to propose ``grasps``, for the row.
        """
        if self.done:
            raise EpisodeOverError(f"episode {self.episode} has ended ({self.end_reason.value})")
        scene, executor = self.scene, self.executor
        result = executor.attempt(scene.data, grasps)
        verdict = self.rule.classify(result)
        outcome = verdict.outcome
        obj = result.object_index if result.object_index >= 0 else None
        lifted = obj if outcome == Outcome.SUCCESS else None
        off = [i for i in result.left_table if scene.active[i] and i != lifted]
        for i in off:
            scene.remove_object(i)
        if outcome == Outcome.SUCCESS and obj is not None:
            scene.remove_object(obj)
            self.removed += 1
        if outcome not in (Outcome.NO_GRASP, Outcome.SIM_ERROR, Outcome.UNREACHABLE):
            if not return_home(executor, scene.data):
                return_home(executor, scene.data, physics=False)
            # An object still moving after the attempt (a cup rolling on its side)
            # can leave the table while the arm returns: it is knocked off too.
            late = off_table(scene.data, scene.active, executor)
            for i in late:
                scene.remove_object(i)
            off += late
        self.knocked += len(off)
        chosen = None
        if result.grasp_index >= 0:
            chosen = ChosenGrasp.from_grasps(grasps, result.grasp_index)
        elif outcome not in (Outcome.NO_GRASP, Outcome.SIM_ERROR):
            chosen = ChosenGrasp.from_grasps(grasps, 0)  # unreachable: the top proposal
        self.executed += outcome.is_executed_attempt
        self.successes += outcome == Outcome.SUCCESS
        record = AttemptRecord(
            episode=self.episode,
            episode_seed=self.episode_seed,
            attempt=self.attempts,
            grasp=chosen,
            outcome=outcome,
            object_index=obj,
            object_name=scene.objects[obj].name if obj is not None else None,
            knocked_off=tuple(scene.objects[i].name for i in off),
            perception_s=perception_s,
            planning_s=result.planning_s if outcome != Outcome.NO_GRASP else None,
            execution_s=result.execution_s if result.execution_s > 0 else None,
            detail=verdict.detail,
        )
        self.attempts += 1
        self.failures = 0 if outcome == Outcome.SUCCESS else self.failures + 1
        limit = self.task.episode.max_consecutive_failures
        if outcome == Outcome.NO_GRASP:
            self._stopped = EndReason.NO_GRASP
        elif outcome == Outcome.SIM_ERROR:
            self._stopped = EndReason.SIM_ERROR
        elif limit and self.failures >= limit:
            self._stopped = EndReason.CONSECUTIVE_FAILURES
        return AttemptStep(record, result, verdict)

    @property
    def success_rate(self) -> float | None:
        """Successes over executed attempts so far (None before the first executed one)."""
        return self.successes / self.executed if self.executed else None

    def result(self, policy: str, wall_s: float) -> EpisodeRecord:
        """The episode's row for ``episodes.jsonl``; the episode must have ended."""
        end = self.end_reason
        if end is None:
            raise HggdSimError(f"episode {self.episode} has not ended: no episode row yet")
        return EpisodeRecord(
            episode=self.episode,
            episode_seed=self.episode_seed,
            task=self.task.name,
            policy=policy,
            num_objects=self.num_objects,
            objects_removed=self.removed,
            attempts=self.attempts,
            cleared=end == EndReason.CLEARED,
            end_reason=end,
            knocked_off=self.knocked,
            wall_s=wall_s,
        )

    def close(self) -> None:
        self.observer.close()

    def __enter__(self) -> EpisodeStepper:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
