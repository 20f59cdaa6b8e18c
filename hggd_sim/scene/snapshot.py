"""One scene, observed once and written to a folder (``hggd-sim scene``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hggd_sim.render.observer import Observer
from hggd_sim.scene.generate import build_scene
from hggd_sim.scene.io import write_json, write_observation
from hggd_sim.task import TaskSpec


def write_scene_snapshot(task: TaskSpec, seed: int, out: Path, record: bool = False) -> dict[str, Path]:
    """Build the task's scene for ``seed``, render it, and write ``rgb.png``, ``depth.npy``,
    ``camera.json``, ``scene.json`` (and ``scene.rrd`` with ``record``)."""
    scene = build_scene(task.scene, seed, gripper=task.gripper_model)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    with Observer(scene) as observer:
        obs = observer.observe(rng, segmentation=True)
    paths = write_observation(out, obs.without_privileged())
    payload = {"task": task.name, **scene.to_json()}
    paths["scene"] = Path(out) / "scene.json"
    write_json(paths["scene"], payload)
    if record:
        from hggd_sim.viz.scene_recording import record_scene

        paths["recording"] = Path(out) / "scene.rrd"
        record_scene(paths["recording"], scene, obs)
    return paths
