"""The Gymnasium face of :class:`~hggd_sim.env.clutter.ClutterEnv`: a thin adapter, one step
per grasp attempt, the same episodes.

``gymnasium.make("hggd_sim/Pile-v0")`` and ``"hggd_sim/Packed-v0"`` once ``hggd_sim.env`` is
imported, or ``gymnasium.make("hggd_sim.env:hggd_sim/Pile-v0")`` without the import
(Gymnasium imports the module before the ``:``). Keyword arguments of ``make`` go to
:class:`GymClutterEnv` (``objects="ycb-test"``, ``privileged=True``, ``render_mode``).

Seeding: ``reset(seed=s)`` starts episode 0 of run seed ``s`` (the scene of episode 0 of
``hggd-sim run --seed s``); later ``reset()`` calls go on with episodes 1, 2, ...;
``options={"episode": i}`` picks episode ``i`` of the current run seed and
``options={"episode_seed": e}`` an explicit episode seed. ``terminated`` is True when the
task's rules ended the episode (cleared, emptied, no grasp, failures in a row, sim error),
``truncated`` when its attempt budget ran out.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from dm_env import specs
from gymnasium import spaces

from hggd_sim.env.clutter import ClutterEnv
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.task import TaskSpec

#: The registered environment ids and their tasks.
ENV_IDS = {"hggd_sim/Pile-v0": "pile", "hggd_sim/Packed-v0": "packed"}


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (once)."""
    for env_id, task in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="hggd_sim.env.gym:GymClutterEnv", kwargs={"task": task})


def _space(spec, charset: str) -> spaces.Space:
    """The Gymnasium space of a dm_env spec (a dict of specs gives a Dict space)."""
    if isinstance(spec, dict):
        return spaces.Dict({k: _space(v, charset) for k, v in spec.items()})
    if isinstance(spec, specs.StringArray):
        text = spaces.Text(max_length=64, min_length=0, charset=charset)
        return spaces.Tuple([text] * spec.shape[0])
    if isinstance(spec, specs.BoundedArray):
        low, high = (np.broadcast_to(b, spec.shape).copy() for b in (spec.minimum, spec.maximum))
        return spaces.Box(low, high, spec.shape, spec.dtype)
    if spec.dtype == np.bool_:
        return spaces.MultiBinary(spec.shape)
    return spaces.Box(-np.inf, np.inf, spec.shape, spec.dtype)


def _value(value, space: spaces.Space):
    """An observation entry as its space holds it (a string array becomes a tuple of str)."""
    if isinstance(space, spaces.Dict):
        return {k: _value(value[k], s) for k, s in space.spaces.items()}
    if isinstance(space, spaces.Tuple):
        return tuple(str(v) for v in value)
    if isinstance(space, spaces.MultiBinary):
        return np.asarray(value, dtype=np.int8)
    return value


class GymClutterEnv(gymnasium.Env):
    """A Gymnasium environment over :class:`ClutterEnv` (same observation, action, rules).

    Args:
        task, objects, privileged: as for :class:`ClutterEnv`.
        render_mode: None or ``"rgb_array"`` (``render()`` returns the camera's last RGB
            image, (H, W, 3) uint8).

    ``info`` after a step: ``outcome``, ``object_name``, ``knocked_off``, ``attempt``,
    ``rise_m``, ``sim_time_s``, ``detail``, ``episode_seed`` and, once the episode ended,
    ``end_reason``; the full row with its timings is ``env.unwrapped.dm_env.last_attempt``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(
        self,
        task: str | TaskSpec = "pile",
        objects: str | None = None,
        privileged: bool = False,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.dm_env = ClutterEnv(task, objects=objects, privileged=privileged)
        names = {s.name for s in self.dm_env.pool.sources}
        self._charset = "".join(sorted(set("".join(names))))
        self.observation_space = _space(self.dm_env.observation_spec(), self._charset)
        a = self.dm_env.action_spec()
        self.action_space = spaces.Box(a.minimum, a.maximum, a.shape, a.dtype)
        self._rgb: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"episode", "episode_seed"}
        if unknown:
            raise ValueError(f"reset options: unknown {sorted(unknown)}; valid: episode, episode_seed")
        if "episode_seed" in options:
            if seed is not None or "episode" in options:
                raise ValueError("reset: options['episode_seed'] goes alone, without seed or 'episode'")
            ts = self.dm_env.reset(episode_seed=options["episode_seed"])
        else:
            ts = self.dm_env.reset(run_seed=seed, episode=options.get("episode"))
        return self._obs(ts.observation), {"episode_seed": self.dm_env.episode_seed}

    def step(self, action: np.ndarray | Grasps):
        env = self.dm_env
        if env.needs_reset:
            raise RuntimeError("the episode has ended (or never started): call reset()")
        ts = env.step(action)
        row, execution = env.last_attempt.record, env.last_attempt.execution
        info = {
            "outcome": row.outcome.value,
            "object_name": row.object_name,
            "knocked_off": row.knocked_off,
            "attempt": row.attempt,
            "rise_m": execution.rise_m,
            "sim_time_s": execution.sim_time_s,
            "detail": row.detail,
            "episode_seed": row.episode_seed,
        }
        terminated = truncated = False
        if ts.last():
            info["end_reason"] = env.end_reason.value
            truncated = ts.discount == 1.0
            terminated = not truncated
        return self._obs(ts.observation), float(ts.reward), terminated, truncated, info

    def _obs(self, observation: dict) -> dict:
        self._rgb = observation["rgb"]
        return _value(observation, self.observation_space)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._rgb is None:
            return None
        return self._rgb.copy()

    def close(self) -> None:
        self.dm_env.close()
