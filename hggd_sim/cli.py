"""The ``hggd-sim`` command line: parse, build configs, call the library."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

from hggd_sim.errors import HggdSimError

#: The policy `hggd-sim demo` and `hggd-sim run` use unless told otherwise.
DEMO_POLICY = "hggd"


def _setup_env() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])


def cmd_scene(args: argparse.Namespace) -> int:
    from hggd_sim.scene.snapshot import write_scene_snapshot
    from hggd_sim.task import load_task

    task = load_task(args.task)
    if args.objects:
        task = task.with_objects(args.objects)
    t0 = time.perf_counter()
    paths = write_scene_snapshot(task, args.seed, Path(args.out), record=args.record)
    scene = json.loads(paths["scene"].read_text())
    active = [o["name"] for o in scene["objects"] if o["active"]]
    print(f"{task.name} seed {args.seed}: {len(active)} objects ({', '.join(active)})")
    for key, path in paths.items():
        print(f"  {key:13s} {path}")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_assets_build(args: argparse.Namespace) -> int:
    from hggd_sim.objects.decompose import DecompositionParams, build_cache
    from hggd_sim.objects.sets import resolve_objects

    sources = resolve_objects(args.set)
    cache = Path(args.cache) if args.cache else None
    report = build_cache(sources, DecompositionParams(), cache, workers=args.workers)
    print(
        f"{args.set}: {len(report.built)} decomposed, {len(report.cached)} already cached, "
        f"{len(report.failed)} failed"
    )
    for name, why in report.failed.items():
        print(f"  skipped {name}: {why}")
    return 0


def cmd_objects(args: argparse.Namespace) -> int:
    from hggd_sim.objects.sets import resolve_objects
    from hggd_sim.objects.ycb import EXCLUDED

    if args.excluded:
        for name, why in EXCLUDED.items():
            print(f"{name:28s} {why}")
        return 0
    sources = resolve_objects(args.set)
    for s in sources:
        print(f"{s.set_name:12s} {s.name}")
    print(f"{len(sources)} objects")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from hggd_sim.detectors.registry import load_policy
    from hggd_sim.protocol.runner import RunRequest, format_summary, run
    from hggd_sim.task import load_task

    task = load_task(args.task)
    if args.objects:
        task = task.with_objects(args.objects)
    request = RunRequest(
        task,
        load_policy(args.policy),
        args.episodes,
        args.seed,
        Path(args.out),
        record=args.record,
        resume=args.resume,
    )
    summary = run(request, progress=not args.quiet)
    print(format_summary(summary))
    print(
        f"results in {args.out}/ (attempts.jsonl, episodes.jsonl, summary.json"
        + (", recordings/" if args.record else "")
        + ")"
    )
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    import subprocess

    path = Path(args.file)
    if not path.is_file():
        raise HggdSimError(f"{path}: no such recording")
    return subprocess.call([sys.executable, "-m", "rerun", str(path)])


def cmd_demo(args: argparse.Namespace) -> int:
    args.task, args.objects, args.record, args.resume = "pile", None, True, True
    args.episodes, args.quiet = 1, False
    return cmd_run(args)


def cmd_dataset(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from hggd_sim.grasp.antipodal import AntipodalConfig
    from hggd_sim.labels.dataset import TEST_OBJECTS, DatasetSpec, generate_dataset
    from hggd_sim.labels.scene_labels import SceneLabelConfig

    objects = args.objects or (TEST_OBJECTS if args.split == "test" else "ycb-train,procedural")
    sampling = replace(
        AntipodalConfig(), n_surface_points=args.label_points, n_approach=args.label_approaches
    )
    labels = SceneLabelConfig(sampling)
    spec = DatasetSpec(objects, args.scenes, args.views, args.seed, args.split, labels=labels)
    report = generate_dataset(spec, Path(args.out), workers=args.workers, progress=not args.quiet)
    failed = f", {report.failed} could not be built (listed in the card)" if report.failed else ""
    print(
        f"{args.out}: {report.generated} scenes generated, {report.skipped} already done{failed}, "
        f"{report.total_s:.1f} s; card in {Path(args.out) / 'dataset.json'}"
    )
    return 0


def cmd_eval_offline(args: argparse.Namespace) -> int:
    from hggd_sim.grasp.gripper import GEOMETRY_DIGEST
    from hggd_sim.labels.evaluate import evaluate_offline

    report = evaluate_offline(Path(args.data), args.split, args.policy, seed=args.seed)
    if args.json:
        print(json.dumps(report.to_json(), indent=2))
        return 0
    m = report.metrics
    print(f"{args.policy} on {args.data} [{args.split}], {report.views} views, {m.n_labels} labels:")
    print(f"  CR {m.cr:.3f}   CFR {m.cfr:.3f}   AS {m.as_:.3f}   ({m.n_predictions} predictions)")
    for k, c in zip(report.ks, report.curves, strict=True):
        print(f"  top-{k:<4d} CR {c.cr:.3f}  CFR {c.cfr:.3f}  AS {c.as_:.3f}")
    if report.labels_gripper != GEOMETRY_DIGEST:
        print(
            f"  note: the labels were made with gripper model {report.labels_gripper}, CFR is judged "
            f"with this version's {GEOMETRY_DIGEST} (regenerate the split to compare CR)"
        )
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from hggd_sim.detectors.hggd.train import TrainConfig, train

    config = TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        checkpoint_every=args.checkpoint_every,
        seed=args.seed,
        max_steps=args.max_steps,
        ghm_from=args.ghm_from or "",
        init_from=args.init_from or "",
        shift_epochs=args.shift_epochs,
        centre_pool=args.centre_pool,
    )
    from hggd_sim.detectors.hggd.config import ModelConfig

    model = ModelConfig(
        fusion=not args.no_fusion, multi_label=not args.single_label, anchor_shift=not args.uniform_anchors
    )
    folders = [Path(d) for d in args.data]
    final = train(folders, Path(args.out), config, model, device=args.device, resume=args.resume)
    print(f"trained weights in {final}; losses in {Path(args.out) / 'losses.csv'}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from hggd_sim.experiments.report import write_report

    path = write_report(Path(args.dir))
    print(f"report in {path} (with success_rate.png, outcomes.png, and the offline curves where present)")
    return 0


def cmd_experiment(args: argparse.Namespace) -> int:
    from hggd_sim.experiments.runner import run_experiment
    from hggd_sim.experiments.spec import load_experiment
    from hggd_sim.protocol.runner import format_summary

    def names(text: str | None) -> tuple[str, ...] | None:
        return None if text is None else tuple(n.strip() for n in text.split(",") if n.strip())

    spec = load_experiment(Path(args.spec)).with_overrides(
        tasks=names(args.tasks), policies=names(args.policies), objects=args.objects, episodes=args.episodes
    )
    results = run_experiment(
        spec, Path(args.out), args.workers, resume=args.resume, progress=not args.quiet, ray_address=args.ray
    )
    for r in results:
        print(format_summary(r.summary))
    print(f"{len(results)} runs in {args.out}/; `hggd-sim report {args.out}` writes the report")
    return 0


def cmd_diagnose(args: argparse.Namespace) -> int:
    from hggd_sim.protocol.diagnose import diagnose, format_diagnosis

    episodes = None if args.episodes is None else [int(e) for e in args.episodes.split(",") if e.strip()]
    print(format_diagnosis(diagnose(Path(args.dir), args.object, episodes, args.threads)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hggd-sim", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", help="run one recorded clutter-clearing episode on the defaults")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", default=DEMO_POLICY)
    p.add_argument("--out", default="demo_out")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("run", help="run seeded clutter-clearing episodes with a policy")
    p.add_argument("--task", default="pile", help="task name (tasks/*.toml) or a .toml path")
    p.add_argument("--policy", default=DEMO_POLICY, help="policy name (policies/*.toml) or a .toml path")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.add_argument("--objects", help="override the task's object set, e.g. ycb-test or mesh-dir:PATH")
    p.add_argument("--record", action="store_true", help="write recordings/episode_XXXX.rrd")
    p.add_argument("--resume", action="store_true", help="continue a killed run in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("diagnose", help="replay a run's attempts on one object and say why they failed")
    p.add_argument("dir", help="a run directory (hggd-sim run --out, or one cell of an experiment)")
    p.add_argument("--object", required=True, help="object name as in attempts.jsonl, e.g. 065-j_cups")
    p.add_argument("--episodes", help="only these episodes, comma-separated")
    p.add_argument(
        "--threads", type=int, default=0, help="torch threads (for a run whose config.json lacks them)"
    )
    p.set_defaults(func=cmd_diagnose)

    p = sub.add_parser("view", help="open a recording (.rrd) in the rerun viewer")
    p.add_argument("file")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("scene", help="build one scene and write rgb.png, depth.npy, camera.json, scene.json")
    p.add_argument("--task", default="pile", help="task name (tasks/*.toml) or a .toml path")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.add_argument("--objects", help="override the task's object set, e.g. ycb-test or mesh-dir:PATH")
    p.add_argument("--record", action="store_true", help="also write a rerun recording scene.rrd")
    p.set_defaults(func=cmd_scene)

    p = sub.add_parser("assets", help="object assets")
    asub = p.add_subparsers(dest="assets_command", required=True)
    b = asub.add_parser("build", help="convex-decompose an object set into the cache (CoACD)")
    b.add_argument("--set", default="ycb", help="object-set spec, e.g. ycb, procedural, mesh-dir:PATH")
    b.add_argument("--cache", help="cache folder (default: $HGGD_SIM_CACHE or ~/.cache/hggd_sim)")
    b.add_argument("--workers", type=int, default=2)
    b.set_defaults(func=cmd_assets_build)

    p = sub.add_parser("objects", help="list the objects of a set")
    p.add_argument("--set", default="ycb")
    p.add_argument("--excluded", action="store_true", help="list the excluded YCB objects and why")
    p.set_defaults(func=cmd_objects)

    p = sub.add_parser("dataset", help="generate a labelled grasp dataset (scenes, views, labels.npz)")
    p.add_argument("--objects", help="object sets (default ycb-train,procedural; ycb-test for --split test)")
    p.add_argument("--scenes", type=int, default=10)
    p.add_argument("--views", type=int, default=4, help="camera views per scene")
    p.add_argument("--out", required=True)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--split", choices=["train", "test"], default="train", help="train (with val) or test")
    p.add_argument(
        "--label-points", type=int, default=1000, help="surface points sampled per object for its labels"
    )
    p.add_argument(
        "--label-approaches", type=int, default=12, help="approach directions per contact pair for the labels"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_dataset)

    p = sub.add_parser("eval-offline", help="CR, CFR and AS of a policy on a dataset split")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--split", default="test", help="train, val or test")
    p.add_argument("--policy", default=DEMO_POLICY, help="policy name (policies/*.toml) or a .toml path")
    p.add_argument("--seed", type=int, default=0, help="seed of the detector's rng")
    p.add_argument("--json", action="store_true", help="print a JSON object with cr, cfr, as")
    p.set_defaults(func=cmd_eval_offline)

    p = sub.add_parser("train", help="train HGGD (GHM + NMG) on a dataset's train split")
    p.add_argument(
        "--data",
        required=True,
        nargs="+",
        metavar="DIR",
        help="dataset folders (hggd-sim dataset --out); their train views are joined in this order",
    )
    p.add_argument("--out", required=True, help="run folder: last.pt, model.pt, losses.csv, train.json")
    p.add_argument("--epochs", type=int, default=3)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--checkpoint-every", type=int, default=100, help="steps between last.pt writes")
    p.add_argument(
        "--max-steps", type=int, default=0, help="stop after this many steps (0: the epochs decide)"
    )
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--no-fusion", action="store_true", help="ablation: no semantic-to-point fusion")
    p.add_argument("--single-label", action="store_true", help="ablation: one-hot anchor targets")
    p.add_argument("--uniform-anchors", action="store_true", help="ablation: no anchor shifting")
    p.add_argument(
        "--ghm-from",
        metavar="CHECKPOINT",
        help="copy this checkpoint's GHM, freeze it and train only NMG (the NMG ablations)",
    )
    p.add_argument(
        "--init-from",
        metavar="CHECKPOINT",
        help="start every weight and the anchors from this checkpoint and train on (new schedule)",
    )
    p.add_argument(
        "--shift-epochs", type=int, default=1, help="anchor shifting runs in this many first epochs"
    )
    p.add_argument(
        "--centre-pool",
        type=int,
        default=0,
        help="draw NMG's 6 predicted training centres per view at random from the best N (0: the best 6)",
    )
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("experiment", help="run every (task, policy) cell of an experiment TOML")
    p.add_argument("spec", help="experiment .toml, e.g. experiments/compare.toml")
    p.add_argument("--out", required=True, help="folder of the run directories <task>-<policy>/")
    p.add_argument(
        "--workers",
        type=int,
        help="worker processes per cell (spawned; default 1), or with --ray actors per cell "
        "(default: one per CPU of the cluster)",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        help='run the episodes on a Ray cluster: "local" starts one on this machine, "auto" joins '
        'the one `ray start` started here, HOST:PORT joins a head node (needs pip install -e ".[ray]")',
    )
    p.add_argument("--resume", action="store_true", help="continue a killed experiment in --out")
    p.add_argument("--tasks", help="comma-separated tasks, replacing the spec's")
    p.add_argument("--policies", help="comma-separated policies, replacing the spec's")
    p.add_argument("--objects", help="object-set override for every task, e.g. ycb-test")
    p.add_argument("--episodes", type=int, help="episodes per cell, replacing the spec's")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_experiment)

    p = sub.add_parser("report", help="write DIR/report.md and plots for every run under DIR")
    p.add_argument("dir")
    p.set_defaults(func=cmd_report)
    return parser


def main(argv: list[str] | None = None) -> int:
    _setup_env()
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except HggdSimError as exc:
        print(f"hggd-sim: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
