"""Benchmark: observation rendering and scene build + settle times.

Targets (issue: objects, scenes and observations):
- one 640x360 RGB-D observation in at most 60 ms median;
- building and settling an 8-object scene from cached decompositions in at most 3 s median.

Run: ``python experiments/bench_scene.py [--scenes N] [--renders N]``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from hggd_sim.render.observer import Observer  # noqa: E402
from hggd_sim.scene.generate import ObjectPool, build_scene  # noqa: E402
from hggd_sim.task import load_task  # noqa: E402


def _median_ms(xs: list[float]) -> str:
    return f"{1000 * float(np.median(xs)):8.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=8)
    parser.add_argument("--renders", type=int, default=40)
    args = parser.parse_args()

    rows = []
    for task_name in ("pile", "packed"):
        task = load_task(task_name)
        recipe = dataclasses.replace(task.scene, num_objects=(8, 8))
        cold, warm, objects = [], [], []
        pool = ObjectPool.from_recipe(recipe)
        for seed in range(args.scenes):
            t = time.perf_counter()
            build_scene(recipe, seed, ObjectPool.from_recipe(recipe))
            cold.append(time.perf_counter() - t)
            t = time.perf_counter()
            scene = build_scene(recipe, seed, pool)
            warm.append(time.perf_counter() - t)
            objects.append(int(scene.active.sum()))
        render, render_seg = [], []
        with Observer(scene) as observer:
            observer.observe()
            for _ in range(args.renders):
                t = time.perf_counter()
                observer.observe()
                render.append(time.perf_counter() - t)
            for _ in range(max(3, args.renders // 5)):
                t = time.perf_counter()
                observer.observe(segmentation=True)
                render_seg.append(time.perf_counter() - t)
        rows.append((task_name, cold, warm, objects, render, render_seg))

    print(
        f"# bench_scene on {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"MUJOCO_GL={os.environ['MUJOCO_GL']}"
    )
    print("| task | objects (mean) | build+settle cold ms | build+settle warm ms | RGB-D ms | RGB-D+seg ms |")
    print("|---|---|---|---|---|---|")
    for name, cold, warm, objects, render, seg in rows:
        print(
            f"| {name} | {np.mean(objects):.1f} | {_median_ms(cold)} | {_median_ms(warm)} | "
            f"{_median_ms(render)} | {_median_ms(seg)} |"
        )
    print(
        "\nMedians. cold = fresh object pool (meshes and hulls read from the cache); "
        "warm = pool reused, as within a run. Targets: RGB-D <= 60 ms, build+settle <= 3000 ms."
    )


if __name__ == "__main__":
    main()
