"""HGGD detection latency at 640x360 on this CPU: end to end and per stage, per variant.

    python experiments/bench_hggd.py [--checkpoint PATH] [--objects ycb-test] [--scenes 6] [--repeats 5]
        [--variants ...] [--classes native,avx2]

Renders ``--scenes`` seeded ``pile`` scenes, then times one detection (RGB-D in, ranked
collision-free world grasps out: ``HggdDetector`` followed by its policy's post-processing
pipeline, as ``make_detector`` builds it) on each, ``--repeats`` times after one warm-up
call. The named variants take the ``hggd`` policy's pipeline. Variants:

* ``torch-fp32``: float32, torch, NMG as trained (batch norm, Conv1d);
* ``torch-fp32+fused``: float32, torch, NMG's batch norms folded into plain GEMMs
  (:class:`hggd_sim.detectors.hggd.nmg.FusedNMG`);
* ``openvino-fp32``: float32, NMG compiled by OpenVINO
  (:class:`hggd_sim.detectors.hggd.openvino_nmg.OpenVinoNMG`);
* ``bf16+fused``: bfloat16 autocast, torch, folded NMG (fast only with native bf16);
* ``openvino-int8``: NMG quantised to int8 by NNCF (needs ``pip install nncf``; calibrated
  on the first scene's regions: a speed figure only, its accuracy is not validated);
* any other name is a policy (``policies/<name>.toml`` or a path) with its own settings,
  ``precision``, ``device`` and ``runtime`` at ``auto``: by default ``hggd``, the policy
  whose latency the targets are for.

Each class of ``--classes`` runs in its own process: ``native`` as the machine is, ``avx2``
with torch, oneDNN and numpy held to AVX2 (``ATEN_CPU_CAPABILITY=avx2``,
``ONEDNN_MAX_CPU_ISA=AVX2``, ``NPY_DISABLE_CPU_FEATURES`` for the AVX-512 features this CPU
has). OpenVINO's CPU plugin does not read ``ONEDNN_MAX_CPU_ISA``: on an AVX-512 machine its
``avx2`` rows are not AVX2 figures.

Prints, per class, the CPU, torch's capability, what ``auto`` resolves to, and a table of
median milliseconds per stage (the detector's, then ``post``: the pipeline's ``post.<stage>``
timings summed), with NMG's GFLOP/s. Targets for the ``hggd`` policy: median
<= 150 ms on an AVX2-only CPU, <= 100 ms with AMX.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("OPENVINO_TELEMETRY_OPTOUT", "1")

#: The detector's stages (``last_timings``), then ``post``, the pipeline's ``post.*`` summed.
DETECTOR_STAGES = ("preprocess", "ghm", "regions", "nmg", "decode")
STAGES = (*DETECTOR_STAGES, "post")
DEFAULT_VARIANTS = "torch-fp32,torch-fp32+fused,openvino-fp32,bf16+fused,openvino-int8,hggd"


def _avx2_env() -> dict[str, str]:
    """This process's environment with torch, oneDNN and numpy held to AVX2."""
    from numpy._core._multiarray_umath import __cpu_features__ as features

    env = dict(os.environ, ATEN_CPU_CAPABILITY="avx2", ONEDNN_MAX_CPU_ISA="AVX2")
    avx512 = [f for f, on in features.items() if on and f.startswith("AVX512")]
    if avx512:
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(avx512)
    return env


def nmg_gflop(model) -> float:
    """NMG's point-layer arithmetic for 48 regions, GFLOP (2 per multiply-add)."""
    import torch

    from hggd_sim.detectors.hggd.nmg import FusedNMG

    folded = FusedNMG(model.nmg).layers[torch.float32]
    points = 48 * model.config.group_points
    macs = sum(w.shape[0] * w.shape[1] for k in ("tnet_features", "mlp1", "mlp2") for w, _ in folded[k])
    return 2 * macs * points / 1e9


class _Int8NMG:
    """NMG quantised to int8 by NNCF's post-training quantisation, run by OpenVINO."""

    def __init__(self, nmg, calibration) -> None:
        import nncf
        import openvino as ov
        import torch

        n, c = nmg.config.group_points, nmg.config.feature_dim
        shapes = [ov.PartialShape([-1, n, 3]), ov.PartialShape([-1, n, c]), ov.PartialShape([-1, 3])]
        example = tuple(torch.zeros(2, *s) for s in ((n, 3), (n, c), (3,)))
        model = ov.convert_model(nmg.eval(), example_input=example, input=shapes)
        model = nncf.quantize(model, nncf.Dataset([calibration]), subset_size=1)
        config = {"INFERENCE_NUM_THREADS": torch.get_num_threads()}
        self.compiled = ov.Core().compile_model(model, "CPU", config)
        self.request = self.compiled.create_infer_request()

    def __call__(self, points, semantic, grasp2d):
        import torch

        out = self.request.infer([points.numpy(), semantic.numpy(), grasp2d.numpy()])
        return tuple(torch.from_numpy(np.array(out[o])) for o in self.compiled.outputs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="", help="default: the shipped assets/checkpoints/hggd.pt")
    parser.add_argument("--objects", default="ycb-test")
    parser.add_argument("--scenes", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variants", default=DEFAULT_VARIANTS)
    parser.add_argument(
        "--classes", default="native,avx2", help="CPU classes to run, each in its own process"
    )
    parser.add_argument("--_class", default="", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args._class:
        bench(args, args._class)
        return
    for cpu_class in args.classes.split(","):
        if cpu_class not in ("native", "avx2"):
            parser.error(f"--classes: unknown class {cpu_class!r} (native, avx2)")
        env = _avx2_env() if cpu_class == "avx2" else dict(os.environ)
        argv = sys.argv[1:]
        subprocess.run([sys.executable, __file__, *argv, "--_class", cpu_class], env=env, check=True)


def bench(args: argparse.Namespace, cpu_class: str) -> None:
    import torch

    from hggd_sim.detectors.base import run_detect
    from hggd_sim.detectors.hggd.compute import cpu_info, resolve
    from hggd_sim.detectors.hggd.detector import HggdDetector, HggdSettings
    from hggd_sim.detectors.registry import load_policy
    from hggd_sim.postprocess.wrapped_detector import PostProcessedDetector
    from hggd_sim.render.observer import Observer
    from hggd_sim.scene.generate import ObjectPool, build_scene
    from hggd_sim.task import load_task

    task = load_task("pile").with_objects(args.objects)
    pool = ObjectPool.from_recipe(task.scene)
    observations = []
    for k in range(args.scenes):
        scene = build_scene(task.scene, args.seed + k, pool)
        with Observer(scene) as observer:
            observations.append(observer.observe(np.random.default_rng([args.seed, k])))
    base = HggdSettings(checkpoint=args.checkpoint)
    variants = {
        "torch-fp32": replace(base, precision="fp32", runtime="torch", fused_nmg=False),
        "torch-fp32+fused": replace(base, precision="fp32", runtime="torch", fused_nmg=True),
        "openvino-fp32": replace(base, precision="fp32", runtime="openvino"),
        "bf16+fused": replace(base, precision="bf16", runtime="torch", fused_nmg=True),
        "openvino-int8": replace(base, precision="fp32", runtime="openvino"),
    }
    auto = resolve()
    print(
        f"\n[{cpu_class}] CPU: {cpu_info().describe()}; torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads; auto resolves to {auto.precision} on {auto.device} "
        f"with {auto.runtime}\n{args.scenes} pile scenes ({args.objects}), "
        f"{args.repeats} calls each after a warm-up"
    )
    header = (
        f"{'variant':<18}"
        + "".join(f"{s:>11}" for s in STAGES)
        + f"{'total':>9}{'grasps':>8}{'NMG GFLOP/s':>13}"
    )
    print(header)
    print("-" * len(header))
    gflop = None
    for name in args.variants.split(","):
        policy = load_policy(name if name not in variants else "hggd")
        if name not in variants:  # a policy: its settings, with --checkpoint
            variants[name] = replace(policy.settings, checkpoint=args.checkpoint)
        try:
            raw = HggdDetector(variants[name])
        except Exception as e:  # a runtime this machine lacks: say so, go on
            print(f"{name:<18}skipped: {e}")
            continue
        detector = PostProcessedDetector(raw, policy.pipeline, task.gripper_model)
        gflop = gflop or nmg_gflop(raw.model)
        if name == "openvino-int8":
            try:
                raw.nmg = _Int8NMG(raw.model.nmg, _calibration(raw, observations[0]))
            except ImportError:
                print(f"{name:<18}skipped: nncf is not installed (pip install nncf)")
                continue
        totals, stages, counts = [], {s: [] for s in STAGES}, []
        for i, obs in enumerate(observations):
            run_detect(detector, obs, np.random.default_rng([args.seed, i, 0]), task.gripper_model)
            for r in range(args.repeats):
                d = run_detect(
                    detector, obs, np.random.default_rng([args.seed, i, r + 1]), task.gripper_model
                )
                totals.append(d.detect_s)
                counts.append(len(d.grasps))
                for s in DETECTOR_STAGES:
                    stages[s].append(d.stage_s.get(s, 0.0))
                stages["post"].append(sum(t for k, t in d.stage_s.items() if k.startswith("post.")))
        cells = "".join(f"{1000 * statistics.median(stages[s]):>11.1f}" for s in STAGES)
        total, grasps = 1000 * statistics.median(totals), statistics.median(counts)
        rate = gflop / statistics.median(stages["nmg"])
        print(f"{Path(name).stem:<18}{cells}{total:>9.1f}{grasps:>8.0f}{rate:>13.0f}")
    print(f"median ms per call; NMG's point layers: {gflop:.1f} GFLOP per call of 48 regions")


def _calibration(detector, obs) -> list:
    """NMG's inputs on one observation (points, semantic, grasp2d), as numpy arrays."""
    captured = []
    inner = detector.nmg

    def capture(points, semantic, grasp2d):
        captured.append([points.numpy(), semantic.numpy(), grasp2d.numpy()])
        return inner(points, semantic, grasp2d)

    detector.nmg = capture
    detector.detect(obs, np.random.default_rng(0))
    detector.nmg = inner
    return captured[0]


if __name__ == "__main__":
    main()
