"""Label-generation timings: one settled 8-object scene, each extra view, a 10k-view estimate.

Run: ``MUJOCO_GL=egl python experiments/bench_labels.py [--objects procedural] [--views 4]``.
The object-grasp cache is warmed first (timed separately: a one-off per object), so the
scene figure is what a dataset pays per scene once the cache holds its objects.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import numpy as np  # noqa: E402

from hggd_sim.labels.object_grasps import clear_object_grasp_cache, object_grasps  # noqa: E402
from hggd_sim.labels.scene_labels import SceneLabelConfig, scene_labels  # noqa: E402
from hggd_sim.labels.view_labels import view_labels, write_view_labels  # noqa: E402
from hggd_sim.labels.views import ViewSampler, set_camera_pose  # noqa: E402
from hggd_sim.render.observer import Observer  # noqa: E402
from hggd_sim.scene.generate import build_scene  # noqa: E402
from hggd_sim.scene.io import write_observation  # noqa: E402
from hggd_sim.task import load_task  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--objects", default="procedural")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--views", type=int, default=4, help="views per scene in the 10k estimate")
    parser.add_argument("--timed-views", type=int, default=8)
    args = parser.parse_args()

    config = SceneLabelConfig()
    task = load_task("pile").with_objects(args.objects)
    recipe = replace(task.scene, num_objects=(8, 8))
    t = time.perf_counter()
    scene = build_scene(recipe, args.seed)
    build_s = time.perf_counter() - t

    t = time.perf_counter()
    for obj in scene.objects:
        object_grasps(obj, config.sampling, config.sample_seed, gripper=task.gripper_model)
    warm_s = time.perf_counter() - t
    clear_object_grasp_cache()  # the scene timing below reads the disk cache, as a fresh worker would

    t = time.perf_counter()
    labels = scene_labels(scene, config, gripper=task.gripper_model)
    labels_s = time.perf_counter() - t

    rng = np.random.default_rng(args.seed)
    sampler = ViewSampler()
    per_view, counts = [], []
    with Observer(scene) as observer, tempfile.TemporaryDirectory() as tmp:
        for j in range(args.timed_views):
            t = time.perf_counter()
            set_camera_pose(scene.model, scene.data, sampler.sample(rng))
            obs = observer.observe(rng)
            found = view_labels(labels, obs.K, obs.T_world_camera, obs.depth_m)
            view_dir = Path(tmp) / f"view_{j:02d}"
            write_observation(view_dir, obs)
            write_view_labels(view_dir / "labels.npz", found)
            per_view.append(time.perf_counter() - t)
            counts.append(len(found))
    view_s = float(np.median(per_view))

    n_views = 10_000
    n_scenes = int(np.ceil(n_views / args.views))
    per_scene = build_s + labels_s + args.views * view_s
    estimate = n_scenes * per_scene
    print(f"scene: {scene.num_objects} objects ({args.objects}), built and settled in {build_s:.2f} s")
    print(f"object grasps, cold cache (one-off per object): {warm_s:.1f} s for {scene.num_objects} objects")
    print(f"scene labels (cached object grasps): {labels_s:.2f} s -> {len(labels)} labels (target <= 10 s)")
    print(
        f"per extra view (render, select, encode, write): median {view_s:.3f} s over {len(per_view)} views, "
        f"labels per view {int(np.median(counts))} median (target <= 0.5 s)"
    )
    print(
        f"10,000 views at {args.views} per scene: {n_scenes} scenes x {per_scene:.2f} s = "
        f"{estimate / 3600:.2f} h on one worker (+ one-off object grasps, about "
        f"{warm_s / scene.num_objects:.1f} s per object in the set)"
    )


if __name__ == "__main__":
    main()
