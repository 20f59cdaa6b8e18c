"""Detect time and grasp count of every registered detector on a few rendered scenes.

    python experiments/bench_detectors.py [--task pile] [--objects procedural] [--scenes 5]

Each detector runs with its policy file's settings (``policies/<name>.toml``, or its
defaults when there is none) on the same scenes; privileged detectors are bound to the
scene first. The oracle's first call on a scene also samples the object-frame grasps of
objects it has not seen (cached for the process): that cost is reported apart ("first"),
the median is over the cached calls, which are what an episode's later attempts pay.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])


def main() -> None:
    from hggd_sim.detectors.base import bind_if_privileged, run_detect
    from hggd_sim.detectors.registry import (
        DETECTORS,
        PolicySpec,
        available_policies,
        load_policy,
        make_detector,
    )
    from hggd_sim.render.observer import Observer
    from hggd_sim.scene.generate import ObjectPool, build_scene
    from hggd_sim.task import load_task

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pile")
    parser.add_argument("--objects", default="procedural")
    parser.add_argument("--scenes", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3, help="calls per scene and detector")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    task = load_task(args.task).with_objects(args.objects)
    pool = ObjectPool.from_recipe(task.scene)
    policies = [
        load_policy(name) if name in available_policies() else PolicySpec(name, name)
        for name in sorted(DETECTORS)
    ]
    detectors = {p.name: make_detector(p, task.gripper_model) for p in policies}
    times: dict[str, list[float]] = {name: [] for name in detectors}
    first: dict[str, list[float]] = {name: [] for name in detectors}
    counts: dict[str, list[int]] = {name: [] for name in detectors}
    stages: dict[str, dict[str, list[float]]] = {name: {} for name in detectors}
    for k in range(args.scenes):
        scene = build_scene(task.scene, args.seed + k, pool)
        with Observer(scene) as observer:
            obs = observer.observe(np.random.default_rng([args.seed, k]), segmentation=True)
        for name, detector in detectors.items():
            bind_if_privileged(detector, scene)
            for r in range(args.repeats):
                det = run_detect(detector, obs, np.random.default_rng([args.seed, k, r]), task.gripper_model)
                (first if r == 0 else times)[name].append(det.detect_s)
                counts[name].append(len(det.grasps))
                if r > 0:
                    for stage, s in det.stage_s.items():
                        stages[name].setdefault(stage, []).append(s)
        print(f"scene {k} ({int(scene.active.sum())} objects) done", flush=True)

    print(f"\n{task.name} / {args.objects}: {args.scenes} scenes, {args.repeats} calls each")
    print(f"{'detector':<12}{'median s':>10}{'max s':>9}{'first s':>9}{'grasps':>9}  stages (median s)")
    for name in detectors:
        t = times[name] or first[name]
        stage_text = ", ".join(f"{s} {statistics.median(v):.3f}" for s, v in stages[name].items())
        print(
            f"{name:<12}{statistics.median(t):>10.3f}{max(t):>9.3f}{max(first[name]):>9.2f}"
            f"{statistics.median(counts[name]):>9.0f}  {stage_text}"
        )


if __name__ == "__main__":
    start = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - start:.1f} s")
