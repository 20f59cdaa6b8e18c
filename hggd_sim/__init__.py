"""hggd-sim: a MuJoCo benchmark for 6-DoF grasp detection in clutter.

The names a script needs, importable from here (``hggd_sim.load_task``), each loaded from
its module on first use so that ``import hggd_sim`` stays light:

- tasks and policies: :func:`load_task`, :func:`available_tasks`, :func:`load_policy`,
  :func:`available_policies`, :func:`make_detector` (a policy's detector with its
  post-processing);
- one scene by hand: :func:`build_scene` (a settled scene of ``task.scene`` for a seed),
  :class:`Observer` (its RGB-D camera, ``observe(rng)`` -> :class:`Observation`), a detector's
  ``detect(obs, rng)`` -> :class:`Grasps`;
- episodes and runs: :class:`EpisodeSetup` with :func:`run_episode`, :class:`RunRequest`
  with :func:`run` (a resumable run folder) and :func:`format_summary`;
  :func:`load_experiment` with :func:`run_experiment`;
- results: :func:`read_finished` (a run folder's config and rows), :func:`load_runs` (every
  run under a folder, with recomputed :class:`Summary` metrics), :func:`write_report`;
- errors: :class:`HggdSimError`, the base of every error a user can cause, and
  :class:`ConfigError`.

docs/api.md walks through a script.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: Public name -> the module that defines it.
_EXPORTS: dict[str, str] = {
    "load_task": "hggd_sim.task",
    "available_tasks": "hggd_sim.task",
    "TaskSpec": "hggd_sim.task",
    "load_policy": "hggd_sim.detectors.registry",
    "available_policies": "hggd_sim.detectors.registry",
    "make_detector": "hggd_sim.detectors.registry",
    "PolicySpec": "hggd_sim.detectors.registry",
    "build_scene": "hggd_sim.scene.generate",
    "Observer": "hggd_sim.render.observer",
    "Observation": "hggd_sim.render.observation",
    "Grasps": "hggd_sim.grasp.grasps",
    "EpisodeSetup": "hggd_sim.protocol.episode",
    "run_episode": "hggd_sim.protocol.episode",
    "RunRequest": "hggd_sim.protocol.run",
    "run": "hggd_sim.protocol.run",
    "format_summary": "hggd_sim.protocol.run",
    "load_experiment": "hggd_sim.study.spec",
    "run_experiment": "hggd_sim.study.cells",
    "read_finished": "hggd_sim.protocol.store",
    "Summary": "hggd_sim.protocol.metrics",
    "load_runs": "hggd_sim.study.report",
    "write_report": "hggd_sim.study.report",
    "HggdSimError": "hggd_sim.errors",
    "ConfigError": "hggd_sim.errors",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'hggd_sim' has no attribute '{name}'")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
