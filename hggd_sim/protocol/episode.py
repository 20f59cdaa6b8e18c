"""One clutter-clearing episode of a run: detect, select, execute, until the scene is clear.

The episode's state and rules are :class:`~hggd_sim.protocol.stepper.EpisodeStepper`'s;
this loop adds the detector, the timings and the optional recording. A ``sim_error`` ends
the episode; the run goes on.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hggd_sim.detectors.base import Detector, run_detect
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.protocol.records import AttemptRecord, EpisodeRecord
from hggd_sim.protocol.stepper import EpisodeStepper
from hggd_sim.render.observation import Observation
from hggd_sim.scene.generate import ObjectPool
from hggd_sim.scene.scene import Scene
from hggd_sim.task import TaskSpec


@dataclass(frozen=True)
class EpisodeSetup:
    """What an episode needs besides its index and seed."""

    task: TaskSpec
    policy: str
    detector: Detector
    pool: ObjectPool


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
    with EpisodeStepper(task, setup.pool, episode, episode_seed) as stepper:
        scene = stepper.scene
        if detector.privileged:
            detector.bind_scene(scene)
        tap = None
        if recording is not None:
            from hggd_sim.viz.episode_tap import EpisodeTap

            app_id = f"hggd_sim-{task.name}-{setup.policy}"
            tap = EpisodeTap(
                recording, scene, app_id, np.random.default_rng(stepper.record_seq), task.gripper_model
            )
        try:
            while not stepper.done:
                t0 = time.perf_counter()
                obs = stepper.observe(segmentation=detector.privileged)
                detection = run_detect(
                    detector, obs, stepper.detect_rng, stepper.gripper
                )  # the privileged rule, checked
                grasps = detection.grasps
                perception_s = time.perf_counter() - t0
                if tap is not None:  # the scene has not moved since the observation
                    tap.observed(stepper.attempts, obs)
                if inspect is not None:
                    inspect(scene, obs, grasps)
                step = stepper.attempt(grasps, perception_s)
                record = step.record
                on_attempt(record)
                if tap is not None:
                    rate = stepper.success_rate
                    tap.attempted(record, step.execution, grasps, detector, rate, removed=detection.removed)
        finally:
            if tap is not None:
                tap.close()
        return stepper.result(setup.policy, time.perf_counter() - start)
