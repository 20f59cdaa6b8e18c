"""One clutter-clearing episode: detect, select, execute, until the scene is clear.

The loop follows the seed paper's robot experiments: repeat detect-and-grasp until the
table is clear, the detector returns no grasp, or ``max_attempts`` attempts are used (and,
as an option of the task, VGN's stop after ``max_consecutive_failures`` failures in a row).
A ``sim_error`` ends the episode; the run goes on. Every attempt gets exactly one outcome.
An object that leaves the table during an attempt, or while the arm returns home after it,
is knocked off by that attempt (episode rules version 2, ``PROTOCOL_VERSION`` in the store).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from hggd_sim.detectors.base import Detector
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.records import AttemptRecord, ChosenGrasp, EndReason, EpisodeRecord
from hggd_sim.render.observation import Observation
from hggd_sim.render.observer import Observer
from hggd_sim.robot.execute import ExecutionOptions, ExecutionResult, GraspExecutor
from hggd_sim.robot.outcomes import on_table
from hggd_sim.robot.reset import return_home
from hggd_sim.scene.generate import ObjectPool, build_scene
from hggd_sim.scene.scene import Scene
from hggd_sim.task import TaskSpec

#: Body poses are recorded every this many seconds of sim time (25 Hz).
POSE_PERIOD_S = 0.04
#: Points of the cloud drawn in a recording (a random subset of the valid pixels).
RECORDED_POINTS = 20_000


@dataclass(frozen=True)
class EpisodeSetup:
    """What an episode needs besides its index and seed."""

    task: TaskSpec
    policy: str
    detector: Detector
    pool: ObjectPool


def execution_options(task: TaskSpec) -> ExecutionOptions:
    """The executor's options with the task's success rule (hold time, lift height)."""
    return replace(ExecutionOptions(), hold_s=task.episode.hold_s, success_rise_m=task.episode.lift_m)


class _PoseLogger:
    """Logs body poses at 25 Hz of sim time through MuJoCo's control callback."""

    def __init__(self, recorder, scene: Scene) -> None:
        from hggd_sim.viz.mujoco_meshes import body_poses, visual_meshes

        self.recorder, self.scene = recorder, scene
        self.meshes = visual_meshes(scene.model)
        self._body_poses = body_poses
        self.next_t = 0.0
        recorder.log_static_meshes(self.meshes)
        self.log(force=True)

    def log(self, force: bool = False) -> None:
        d = self.scene.data
        if force or d.time >= self.next_t:
            self.recorder.log_body_poses(d.time, self._body_poses(self.scene.model, d, self.meshes))
            self.next_t = d.time + POSE_PERIOD_S

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if data is self.scene.data:
            self.log()


def _record_attempt(recorder, attempt: int, obs, grasps: Grasps, result: ExecutionResult, name, rate, rng):
    from hggd_sim.render.pointcloud import depth_to_world_points

    valid = obs.depth_m > 0
    points = depth_to_world_points(obs.depth_m, obs.K, obs.T_world_camera)
    keep = rng.permutation(len(points))[:RECORDED_POINTS]
    recorder.log_observation(attempt, obs, points[keep], obs.rgb[valid][keep])
    chosen = result.grasp_index if result.grasp_index >= 0 else None
    recorder.log_grasps(attempt, grasps, chosen)
    recorder.log_outcome(attempt, result.outcome, name, result.detail)
    if rate is not None:
        recorder.log_success_rate(attempt, rate)


def off_table(data: mujoco.MjData, active: np.ndarray, executor: GraspExecutor) -> list[int]:
    """Indices of the ``active`` objects whose centre has left the table (:func:`on_table`)."""
    present = on_table(data, executor.handles, executor.options.workspace)
    return [int(i) for i in np.flatnonzero(np.asarray(active, dtype=bool) & ~present)]


def run_episode(
    setup: EpisodeSetup,
    episode: int,
    episode_seed: int,
    on_attempt: Callable[[AttemptRecord], None],
    recording: str | None = None,
    inspect: Callable[[Scene, Observation, Grasps], None] | None = None,
) -> EpisodeRecord:
    """Run one episode; each attempt row is handed to ``on_attempt`` as soon as it ends.

    The scene seed is the episode seed; the detector and the depth noise draw from their
    own streams spawned from it, so an episode replays exactly on one machine.
    ``inspect`` (diagnosis only, :mod:`hggd_sim.protocol.diagnose`) is called with the scene,
    the observation and the detector's grasps before each attempt is executed; it must
    not change the scene.
    """
    start = time.perf_counter()
    task, detector = setup.task, setup.detector
    scene = build_scene(task.scene, episode_seed, setup.pool)
    noise_seq, detect_seq, record_seq = np.random.SeedSequence([episode_seed, 1]).spawn(3)
    noise_rng, detect_rng = np.random.default_rng(noise_seq), np.random.default_rng(detect_seq)
    executor = GraspExecutor(scene.model, scene.robot, execution_options(task))
    if detector.privileged:
        detector.bind_scene(scene)
    recorder = logger = None
    if recording is not None:
        from hggd_sim.viz.recording import EpisodeRecorder

        recorder = EpisodeRecorder(recording, app_id=f"hggd_sim-{task.name}-{setup.policy}")
        logger = _PoseLogger(recorder, scene)
        mujoco.set_mjcb_control(logger)
    num_objects = int(scene.active.sum())
    removed = knocked = failures = successes = executed = attempt = 0
    end: EndReason | None = None
    try:
        with Observer(scene) as observer:
            while attempt < task.episode.max_attempts and scene.active.any():
                t0 = time.perf_counter()
                obs = observer.observe(noise_rng, segmentation=detector.privileged)
                grasps = detector.detect(obs if detector.privileged else obs.without_privileged(), detect_rng)
                perception_s = time.perf_counter() - t0
                if inspect is not None:
                    inspect(scene, obs, grasps)
                result = executor.attempt(scene.data, grasps)
                outcome = result.outcome
                obj = result.object_index if result.object_index >= 0 else None
                off = [i for i in result.knocked_off if scene.active[i]]
                for i in off:
                    scene.remove_object(i)
                if outcome == Outcome.SUCCESS and obj is not None:
                    scene.remove_object(obj)
                    removed += 1
                if outcome not in (Outcome.NO_GRASP, Outcome.SIM_ERROR, Outcome.UNREACHABLE):
                    if not return_home(executor, scene.data):
                        return_home(executor, scene.data, physics=False)
                    # An object still moving after the attempt (a cup rolling on its side)
                    # can leave the table while the arm returns: it is knocked off too.
                    late = off_table(scene.data, scene.active, executor)
                    for i in late:
                        scene.remove_object(i)
                    off += late
                knocked += len(off)
                knocked_names = tuple(scene.objects[i].name for i in off)
                chosen = None
                if result.grasp_index >= 0:
                    chosen = ChosenGrasp.from_grasps(grasps, result.grasp_index)
                elif outcome not in (Outcome.NO_GRASP, Outcome.SIM_ERROR):
                    chosen = ChosenGrasp.from_grasps(grasps, 0)  # unreachable: the top proposal
                executed += outcome not in (Outcome.NO_GRASP, Outcome.SIM_ERROR)
                successes += outcome == Outcome.SUCCESS
                record = AttemptRecord(
                    episode=episode,
                    episode_seed=episode_seed,
                    attempt=attempt,
                    grasp=chosen,
                    outcome=outcome,
                    object_index=obj,
                    object_name=scene.objects[obj].name if obj is not None else None,
                    knocked_off=knocked_names,
                    perception_s=perception_s,
                    planning_s=result.planning_s if outcome != Outcome.NO_GRASP else None,
                    execution_s=result.execution_s if result.execution_s > 0 else None,
                    detail=result.detail,
                )
                on_attempt(record)
                attempt += 1
                if recorder is not None:
                    rate = successes / executed if executed else None
                    name = record.object_name
                    _record_attempt(
                        recorder,
                        record.attempt,
                        obs,
                        grasps,
                        result,
                        name,
                        rate,
                        np.random.default_rng(record_seq),
                    )
                if outcome == Outcome.NO_GRASP:
                    end = EndReason.NO_GRASP
                    break
                if outcome == Outcome.SIM_ERROR:
                    end = EndReason.SIM_ERROR
                    break
                failures = 0 if outcome == Outcome.SUCCESS else failures + 1
                limit = task.episode.max_consecutive_failures
                if limit and failures >= limit:
                    end = EndReason.CONSECUTIVE_FAILURES
                    break
    finally:
        if recorder is not None:
            mujoco.set_mjcb_control(None)
            logger.log(force=True)
            recorder.close()
    if end is None:
        if scene.active.any():
            end = EndReason.MAX_ATTEMPTS
        else:
            end = EndReason.CLEARED if knocked == 0 else EndReason.EMPTIED
    return EpisodeRecord(
        episode=episode,
        episode_seed=episode_seed,
        task=task.name,
        policy=setup.policy,
        num_objects=num_objects,
        objects_removed=removed,
        attempts=attempt,
        cleared=end == EndReason.CLEARED,
        end_reason=end,
        knocked_off=knocked,
        wall_s=time.perf_counter() - start,
    )
