"""The benchmark as environments: :class:`ClutterEnv` (``dm_env``) and, in
:mod:`hggd_sim.env.gym`, its Gymnasium adapter (``gymnasium.make("hggd_sim/Pile-v0")``).

Needs the ``env`` extra: ``pip install -e ".[env]"`` (dm-control, which brings dm_env, and
gymnasium). See docs/env.md.
"""

from __future__ import annotations

try:
    import dm_env  # noqa: F401
except ImportError as exc:  # pragma: no cover - depends on the install
    raise ImportError('hggd_sim.env needs the env extra: pip install -e ".[env]"') from exc

from hggd_sim.env.action import NO_GRASP, action_to_grasps, grasp_action
from hggd_sim.env.clutter import ClutterEnv, observation_from
from hggd_sim.env.gym import GymClutterEnv, register_envs

register_envs()

__all__ = [
    "NO_GRASP",
    "ClutterEnv",
    "GymClutterEnv",
    "register_envs",
    "action_to_grasps",
    "grasp_action",
    "observation_from",
]
