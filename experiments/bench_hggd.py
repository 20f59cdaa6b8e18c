"""HGGD detection latency at 640x360 on this CPU: end to end and per stage, per variant.

    python experiments/bench_hggd.py [--checkpoint PATH] [--objects ycb-test] [--scenes 6] [--repeats 5]

Renders ``--scenes`` seeded ``pile`` scenes, then times ``HggdDetector.detect`` (RGB-D in,
ranked collision-free world grasps out) on each, ``--repeats`` times after one warm-up
call. Variants, each a change the issue asks to measure:

* ``fp32``: float32 throughout, NMG as trained (batch norm, Conv1d);
* ``bf16``: bfloat16 autocast with channels-last images;
* ``bf16+fused``: bf16, and NMG with its batch norms folded into plain GEMMs
  (:class:`hggd_sim.detectors.hggd.nmg.FusedNMG`), with the paper's post-processing only
  (the ``hggd-paper`` policy);
* any other name is a policy (``policies/<name>.toml`` or a path), with its own settings:
  by default ``hggd-clear`` (finger checks) and ``hggd`` (finger checks and moved grasps),
  the policy whose latency the target is for.

Prints a table of median milliseconds per stage and in all; target: median <= 150 ms.
"""

from __future__ import annotations

import argparse
import os
import statistics
from dataclasses import replace
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

STAGES = ("preprocess", "ghm", "regions", "nmg", "decode", "filter", "collision", "nms")


def main() -> None:
    import torch

    from hggd_sim.detectors.base import run_detect
    from hggd_sim.detectors.hggd.detector import HggdDetector, HggdSettings
    from hggd_sim.detectors.registry import load_policy
    from hggd_sim.render.observer import Observer
    from hggd_sim.scene.generate import ObjectPool, build_scene
    from hggd_sim.task import load_task

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="", help="default: the shipped assets/checkpoints/hggd.pt")
    parser.add_argument("--objects", default="ycb-test")
    parser.add_argument("--scenes", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variants", default="fp32,bf16,bf16+fused,hggd-clear,hggd")
    args = parser.parse_args()

    task = load_task("pile").with_objects(args.objects)
    pool = ObjectPool.from_recipe(task.scene)
    observations = []
    for k in range(args.scenes):
        scene = build_scene(task.scene, args.seed + k, pool)
        with Observer(scene) as observer:
            observations.append(observer.observe(np.random.default_rng([args.seed, k])))
    base = HggdSettings(checkpoint=args.checkpoint)
    variants = {
        "fp32": replace(base, bf16=False, fused_nmg=False),
        "bf16": replace(base, bf16=True, fused_nmg=False),
        "bf16+fused": replace(base, bf16=True, fused_nmg=True),
    }
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads; {args.scenes} pile scenes "
        f"({args.objects}), {args.repeats} calls each after a warm-up"
    )
    header = f"{'variant':<12}" + "".join(f"{s:>11}" for s in STAGES) + f"{'total':>9}{'grasps':>8}"
    print(header)
    print("-" * len(header))
    for name in args.variants.split(","):
        if name not in variants:  # a policy: its settings, with --checkpoint
            variants[name] = replace(load_policy(name).settings, checkpoint=args.checkpoint)
        detector = HggdDetector(variants[name])
        totals, stages, counts = [], {s: [] for s in STAGES}, []
        for i, obs in enumerate(observations):
            run_detect(detector, obs, np.random.default_rng([args.seed, i, 0]))
            for r in range(args.repeats):
                d = run_detect(detector, obs, np.random.default_rng([args.seed, i, r + 1]))
                totals.append(d.detect_s)
                counts.append(len(d.grasps))
                for s in STAGES:
                    stages[s].append(d.stage_s.get(s, 0.0))
        cells = "".join(f"{1000 * statistics.median(stages[s]):>11.1f}" for s in STAGES)
        total, grasps = 1000 * statistics.median(totals), statistics.median(counts)
        print(f"{Path(name).stem:<12}{cells}{total:>9.1f}{grasps:>8.0f}")
    print("median ms per call; target: total <= 150 ms at 640x360 on this CPU")


if __name__ == "__main__":
    main()
