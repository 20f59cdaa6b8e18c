"""The clutter-clearing benchmark as a ``dm_env.Environment``: one step is one grasp attempt.

Each episode is an :class:`~hggd_sim.protocol.stepper.EpisodeStepper`, the state machine
``hggd-sim run`` drives, so the scene, the camera, the executor and the stopping rules are
the benchmark's own. Seeding (``seed`` is the run seed of ``hggd-sim run --seed``):

- ``reset()``: the next episode of the run, 0 first, then 1, 2, ...;
- ``reset(episode=i)``: episode ``i`` of the run (``episode_seed(seed, i)``), then i + 1, ...;
- ``reset(run_seed=s)``: switch to run seed ``s``, episode 0;
- ``reset(episode_seed=e)``: the scene of episode seed ``e`` as written in ``attempts.jsonl``
  (its rows carry episode index 0).

Reward 1.0 for a ``success``, else 0.0. The episode ends by the task's rules; the last step
has discount 1.0 when the attempt budget ran out (a truncation) and 0.0 otherwise.
"""

from __future__ import annotations

import time

import dm_env
import numpy as np
from dm_env import specs

from hggd_sim.env.action import ACTION_FIELDS, action_bounds, action_to_grasps
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.records import EndReason, EpisodeRecord
from hggd_sim.protocol.stepper import AttemptStep, EpisodeStepper
from hggd_sim.protocol.store import episode_seed as run_episode_seed
from hggd_sim.render.observation import Observation
from hggd_sim.scene.generate import ObjectPool
from hggd_sim.task import TaskSpec, load_task


def observation_from(obs: dict) -> Observation:
    """The :class:`Observation` a detector takes, from an environment observation."""
    return Observation(obs["rgb"], obs["depth"], obs["K"], obs["T_world_camera"])


class ClutterEnv(dm_env.Environment):
    """Clutter clearing, one grasp attempt per step.

    Args:
        task: a task name (``pile``, ``packed``, ...), a task TOML path, or a TaskSpec.
        objects: override the task's object set (e.g. ``ycb-test``), as ``--objects`` does.
        seed: the run seed; episode ``i`` has the scene of episode ``i`` of
            ``hggd-sim run --seed SEED``.
        privileged: add ``observation["privileged"]``: object names, poses, presence and
            the segmentation, which a real robot does not have.
        policy: the policy name written into :meth:`episode_record`.

    Observation (``observation_spec()``, H x W from the task's camera):
        rgb (H, W, 3) uint8; depth (H, W) float32, metres along the camera z axis, 0 where
        invalid; K (3, 3) float64; T_world_camera (4, 4) float64, OpenCV axes; with
        ``privileged``: object_names (n,) str ("" for an empty slot), object_poses (n, 7)
        float64 world xyz + wxyz of each centre of mass, object_present (n,) bool,
        segmentation (H, W) int32 object index or -1, n the task's largest object count.

    Action: (8,) float64 ``[x, y, z, qw, qx, qy, qz, width_m]`` (:mod:`hggd_sim.env.action`;
    a zero quaternion is "no grasp"), or a ranked :class:`Grasps` batch, of which the
    executor runs the first executable grasp as in ``hggd-sim run``.

    Extras: :attr:`last_attempt` (the attempt row and the executor's measurements),
    :attr:`policy_rng` (the generator ``hggd-sim run`` hands its detector this episode),
    :meth:`episode_record` (the ``episodes.jsonl`` row once the episode has ended) and
    :attr:`scene` (the live scene, privileged).
    """

    def __init__(
        self,
        task: str | TaskSpec = "pile",
        objects: str | None = None,
        seed: int = 0,
        privileged: bool = False,
        policy: str = "env",
    ) -> None:
        spec = task if isinstance(task, TaskSpec) else load_task(task)
        self.task = spec.with_objects(objects) if objects else spec
        self.pool = ObjectPool.from_recipe(self.task.scene)
        self.privileged, self.policy = privileged, policy
        self.run_seed = int(seed)
        self._next_episode = 0
        self._slots = int(self.task.scene.num_objects[1])
        cam = self.task.scene.camera
        self._shape = (int(cam.height), int(cam.width))
        self._stepper: EpisodeStepper | None = None
        self._view = None
        self._last: AttemptStep | None = None
        self._observed_at = 0.0
        self._render_s = 0.0
        self._started = 0.0
        self._needs_reset = True

    # Specs --------------------------------------------------------------------------------

    def observation_spec(self) -> dict:
        h, w = self._shape
        spec = {
            "rgb": specs.BoundedArray((h, w, 3), np.uint8, 0, 255, name="rgb"),
            "depth": specs.BoundedArray((h, w), np.float32, 0.0, np.inf, name="depth"),
            "K": specs.Array((3, 3), np.float64, name="K"),
            "T_world_camera": specs.Array((4, 4), np.float64, name="T_world_camera"),
        }
        if self.privileged:
            n = self._slots
            spec["privileged"] = {
                "object_names": specs.StringArray((n,), name="object_names"),
                "object_poses": specs.Array((n, 7), np.float64, name="object_poses"),
                "object_present": specs.Array((n,), bool, name="object_present"),
                "segmentation": specs.BoundedArray((h, w), np.int32, -1, n - 1, name="segmentation"),
            }
        return spec

    def action_spec(self) -> specs.BoundedArray:
        low, high = action_bounds(self.task.gripper_model)
        return specs.BoundedArray((len(ACTION_FIELDS),), np.float64, low, high, name="grasp")

    def reward_spec(self) -> specs.BoundedArray:
        return specs.BoundedArray((), np.float64, 0.0, 1.0, name="reward")

    # Episodes -----------------------------------------------------------------------------

    def reset(
        self, *, episode: int | None = None, run_seed: int | None = None, episode_seed: int | None = None
    ) -> dm_env.TimeStep:
        """Start an episode (see the module docstring for the seeding rules)."""
        if episode_seed is not None and (episode is not None or run_seed is not None):
            raise ValueError("reset: pass episode_seed alone, or episode and/or run_seed")
        if run_seed is not None:
            self.run_seed, self._next_episode = int(run_seed), 0
        if episode is not None:
            if isinstance(episode, bool) or int(episode) < 0:
                raise ValueError(f"reset: episode must be a non-negative int, got {episode!r}")
            self._next_episode = int(episode)
        if episode_seed is not None:
            index, seed = 0, int(episode_seed)
        else:
            index, seed = self._next_episode, run_episode_seed(self.run_seed, self._next_episode)
            self._next_episode += 1
        self.close()
        self._started = time.perf_counter()
        self._stepper = EpisodeStepper(self.task, self.pool, index, seed)
        if self.privileged:
            from hggd_sim.env.privileged import PrivilegedView

            self._view = PrivilegedView(self._stepper.scene, self._slots)
        self._last = None
        self._needs_reset = False
        return dm_env.restart(self._observe())

    def step(self, action: np.ndarray | Grasps) -> dm_env.TimeStep:
        """One grasp attempt; on a fresh or ended episode, a reset (the action is ignored)."""
        if self._needs_reset:
            return self.reset()
        grasps = action_to_grasps(action, self.task.gripper_model)
        stepper = self._stepper
        # The row's perception time: the render plus the agent's time with the observation.
        perception_s = self._render_s + time.perf_counter() - self._observed_at
        self._last = stepper.attempt(grasps, perception_s)
        reward = 1.0 if self._last.record.outcome == Outcome.SUCCESS else 0.0
        obs = self._observe()
        end = stepper.end_reason
        if end is None:
            return dm_env.transition(reward, obs)
        self._needs_reset = True
        if end == EndReason.MAX_ATTEMPTS:
            return dm_env.truncation(reward, obs)
        return dm_env.termination(reward, obs)

    def _observe(self) -> dict:
        t0 = time.perf_counter()
        obs = self._stepper.observe(segmentation=self.privileged)
        out = {"rgb": obs.rgb, "depth": obs.depth_m, "K": obs.K, "T_world_camera": obs.T_world_camera}
        if self.privileged:
            view = self._view
            out["privileged"] = {
                "object_names": view.object_names(),
                "object_poses": view.object_poses(),
                "object_present": view.object_present(),
                "segmentation": obs.segmentation,
            }
        self._observed_at = time.perf_counter()
        self._render_s = self._observed_at - t0
        return out

    # Extras -------------------------------------------------------------------------------

    @property
    def last_attempt(self) -> AttemptStep | None:
        """The last attempt: ``.record`` is its ``attempts.jsonl`` row (outcome, object,
        knocked-off objects, timings), ``.execution`` the executor's result (``rise_m``,
        ``sim_time_s``, ``detail``). None before the first attempt of an episode."""
        return self._last

    @property
    def policy_rng(self) -> np.random.Generator:
        """The generator ``hggd-sim run`` hands its detector in this episode."""
        return self._active().detect_rng

    @property
    def scene(self):
        """The live :class:`~hggd_sim.scene.scene.Scene` (privileged: for oracles and debugging)."""
        return self._active().scene

    @property
    def end_reason(self) -> EndReason | None:
        """Why the current episode ended, or None while it goes on."""
        return self._active().end_reason

    @property
    def episode_seed(self) -> int:
        """The seed of the current episode (the ``episode_seed`` of its rows)."""
        return self._active().episode_seed

    @property
    def needs_reset(self) -> bool:
        """True before the first episode and after an episode's last step."""
        return self._needs_reset

    def episode_record(self) -> EpisodeRecord:
        """The episode's ``episodes.jsonl`` row; the episode must have ended."""
        return self._active().result(self.policy, time.perf_counter() - self._started)

    def _active(self) -> EpisodeStepper:
        if self._stepper is None:
            raise RuntimeError("no episode: call reset() first")
        return self._stepper

    def close(self) -> None:
        if self._stepper is not None:
            self._stepper.close()
            self._stepper = self._view = None
        self._needs_reset = True
