"""The hggd-sim command line: parse, build configs, call the library.

The words of the help (the command list, the option types) are in :mod:`hggd_sim.cli_format`.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

from hggd_sim import cli_format as fmt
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
    from hggd_sim.objects.cache_build import build_cache
    from hggd_sim.objects.decompose import DecompositionParams
    from hggd_sim.objects.sets import resolve_objects

    sources = resolve_objects(args.set)
    cache = Path(args.cache) if args.cache else None
    report = build_cache(sources, DecompositionParams(), cache, args.workers, timeout_s=args.timeout)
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
    from hggd_sim.protocol.run import RunRequest, format_summary, run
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
    from hggd_sim.viz.viewer import view

    return view(args.file, web=args.web, web_port=args.web_port, grpc_port=args.grpc_port)


def cmd_demo(args: argparse.Namespace) -> int:
    args.task, args.objects, args.record, args.resume = "pile", None, True, True
    args.episodes, args.quiet = 1, False
    return cmd_run(args)


def cmd_dataset(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from hggd_sim.grasp.mesh_antipodal import AntipodalConfig
    from hggd_sim.labels.dataset import SPLIT_OBJECTS, DatasetSpec, generate_dataset
    from hggd_sim.labels.scene_labels import SceneLabelConfig

    objects = args.objects or SPLIT_OBJECTS.get(args.split, "ycb-train,procedural")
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
    if report.labels_gripper != report.gripper:
        print(
            f"  note: the labels were made with gripper model {report.labels_gripper}, CFR is judged "
            f"with this version's {report.gripper} (regenerate the split to compare CR)"
        )
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from hggd_sim.detectors.hggd.curves import CURVE_FILE
    from hggd_sim.detectors.hggd.train_config import load_train_run, run_training

    run = load_train_run(args.config, args.overrides)
    final = run_training(run, Path(args.out) if args.out else None, resume=args.resume)
    curve = final.parent / CURVE_FILE
    also = f"; validations in {curve} (hggd-sim train-curve {final.parent})" if curve.exists() else ""
    print(f"trained weights in {final}; losses in {final.parent / 'losses.csv'}{also}")
    return 0


def cmd_train_curve(args: argparse.Namespace) -> int:
    from hggd_sim.detectors.hggd.curves import format_markdown, format_table, plot_curves, read_curve

    runs = [read_curve(Path(r)) for r in args.runs]
    print(format_markdown(runs) if args.markdown else format_table(runs))
    if args.plot:
        print(f"plot in {plot_curves(runs, Path(args.plot))}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from hggd_sim.study.report import write_report, write_tables

    if args.markdown is not None:
        write_tables(Path(args.dir), args.markdown)
        if args.markdown != "-":
            print(f"results tables in {args.markdown}")
        return 0
    path = write_report(Path(args.dir))
    print(f"report in {path} (with success_rate.png, outcomes.png, and the offline curves where present)")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from hggd_sim.protocol.compare import compare_runs, format_comparison

    print(format_comparison(compare_runs(Path(args.run_a), Path(args.run_b))))
    return 0


def cmd_experiment(args: argparse.Namespace) -> int:
    from hggd_sim.protocol.run import format_summary
    from hggd_sim.study.cells import run_experiment
    from hggd_sim.study.spec import load_experiment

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

    print(format_diagnosis(diagnose(Path(args.dir), args.object, args.episodes, args.threads)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from hggd_sim.objects.coacd_process import DEFAULT_TIMEOUT_S as DECOMPOSE_TIMEOUT_S
    from hggd_sim.viz.viewer import GRPC_PORT, WEB_VIEWER_PORT

    task_help = "task: a name ({tasks}) or a .toml path"
    policy_help = "policy: a name ({policies}) or a .toml path"
    objects_help = "object set instead of the task's, e.g. ycb-test or mesh-dir:PATH (default: the task's)"
    parser = argparse.ArgumentParser(
        prog="hggd-sim", description=fmt.description(), formatter_class=fmt.HelpFormatter
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(
        dest="command", metavar="COMMAND", required=True, help="one of the commands listed above"
    )

    def command(name: str, func, parent=sub) -> argparse.ArgumentParser:
        p = fmt.add_command(parent, name, formatter_class=fmt.HelpFormatter)
        p.set_defaults(func=func)
        return p

    p = command("demo", cmd_demo)
    p.add_argument("--seed", type=fmt.non_negative_int, default=0, help="run seed of the episode")
    p.add_argument("--policy", default=DEMO_POLICY, help=policy_help)
    p.add_argument("--out", default="demo_out", help="run folder; the recording goes to OUT/recordings/")

    p = command("run", cmd_run)
    p.add_argument("--task", default="pile", help=task_help)
    p.add_argument("--policy", default=DEMO_POLICY, help=policy_help)
    p.add_argument("--episodes", type=fmt.positive_int, default=10, help="episodes to run (at least 1)")
    p.add_argument(
        "--seed", type=fmt.non_negative_int, default=0, help="run seed; episode seeds derive from it"
    )
    p.add_argument(
        "--out", required=True, help="run folder: config.json, attempts.jsonl, episodes.jsonl, summary.json"
    )
    p.add_argument("--objects", help=objects_help)
    p.add_argument("--record", action="store_true", help="write OUT/recordings/episode_XXXX.rrd")
    p.add_argument("--resume", action="store_true", help="continue a killed run in --out (same config)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = command("experiment", cmd_experiment)
    p.add_argument("spec", help="experiment .toml, e.g. experiments/compare.toml")
    p.add_argument("--out", required=True, help="folder of the run folders <task>-<policy>/")
    p.add_argument(
        "--workers",
        type=fmt.positive_int,
        help="worker processes per cell (spawned; default 1), or with --ray actors per cell "
        "(default: one per CPU of the cluster)",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        help='run the episodes on a Ray cluster: "local" starts one on this machine, "auto" joins '
        'the one `ray start` started here, HOST:PORT joins a head node (needs pip install -e ".[ray]"; '
        "default: no Ray, local processes)",
    )
    p.add_argument("--resume", action="store_true", help="continue a killed experiment in --out")
    p.add_argument("--tasks", help="comma-separated tasks instead of the spec's (default: the spec's)")
    p.add_argument("--policies", help="comma-separated policies instead of the spec's (default: the spec's)")
    p.add_argument("--objects", help="object set for every task, e.g. ycb-test (default: each task's)")
    p.add_argument(
        "--episodes",
        type=fmt.positive_int,
        help="episodes per cell instead of the spec's (default: the spec's)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")

    p = command("report", cmd_report)
    p.add_argument("dir", help="a folder of run folders (an experiment's --out) or one run folder")
    p.add_argument(
        "--markdown",
        nargs="?",
        const="-",
        metavar="FILE",
        help="write only the markdown results tables, to FILE or (without FILE) to stdout "
        "(default: the whole report, DIR/report.md with its plots)",
    )

    p = command("compare", cmd_compare)
    p.add_argument("run_a", help="run folder A")
    p.add_argument("run_b", help="run folder B, of the same task and seed (the difference is A - B)")

    p = command("diagnose", cmd_diagnose)
    p.add_argument("dir", help="a run folder (hggd-sim run --out, or one cell of an experiment)")
    p.add_argument("--object", required=True, help="object name as in attempts.jsonl, e.g. 065-j_cups")
    p.add_argument(
        "--episodes", type=fmt.index_list, help="only these episodes, comma-separated (default: all)"
    )
    p.add_argument(
        "--threads",
        type=fmt.non_negative_int,
        default=0,
        help="torch threads for a run whose config.json lacks them (0: as recorded)",
    )

    p = command("view", cmd_view)
    p.add_argument("file", help="a recording, e.g. demo_out/recordings/episode_0000.rrd")
    p.add_argument("--web", action="store_true", help="serve the web viewer even where there is a display")
    p.add_argument("--web-port", type=fmt.port, default=WEB_VIEWER_PORT, help="port of the web viewer page")
    p.add_argument(
        "--grpc-port", type=fmt.port, default=GRPC_PORT, help="port of the recording's gRPC server"
    )

    p = command("scene", cmd_scene)
    p.add_argument("--task", default="pile", help=task_help)
    p.add_argument("--seed", type=fmt.non_negative_int, default=0, help="scene seed")
    p.add_argument("--out", required=True, help="folder for rgb.png, depth.npy, camera.json, scene.json")
    p.add_argument("--objects", help=objects_help)
    p.add_argument("--record", action="store_true", help="also write a rerun recording scene.rrd")

    p = command("objects", cmd_objects)
    p.add_argument(
        "--set", default="ycb", help="object-set spec, e.g. ycb, ycb-test, procedural, mesh-dir:PATH"
    )
    p.add_argument("--excluded", action="store_true", help="list the excluded YCB objects and why")

    p = command("assets", cmd_assets_build)
    asub = p.add_subparsers(
        dest="assets_command", metavar="ACTION", required=True, help="the action, one of:"
    )
    b = asub.add_parser(
        "build",
        help="convex-decompose an object set into the cache (CoACD)",
        description="Convex-decompose an object set into the cache (CoACD).",
        formatter_class=fmt.HelpFormatter,
    )
    b.add_argument("--set", default="ycb", help="object-set spec, e.g. ycb, procedural, mesh-dir:PATH")
    b.add_argument("--cache", help="cache folder (default: $HGGD_SIM_CACHE or ~/.cache/hggd_sim)")
    b.add_argument("--workers", type=fmt.positive_int, default=2, help="CoACD child processes at a time")
    b.add_argument(
        "--timeout",
        type=fmt.positive_float,
        default=DECOMPOSE_TIMEOUT_S,
        help="seconds one mesh may take before its CoACD process is stopped and the mesh skipped",
    )

    p = command("dataset", cmd_dataset)
    p.add_argument(
        "--objects",
        help="object sets (default: ycb-train,procedural; ycb-val for --split val; ycb-test for test)",
    )
    p.add_argument("--scenes", type=fmt.positive_int, default=10, help="scenes to generate")
    p.add_argument("--views", type=fmt.positive_int, default=4, help="camera views per scene")
    p.add_argument("--out", required=True, help="dataset folder: dataset.json and scenes/<id>/")
    p.add_argument("--workers", type=fmt.positive_int, default=1, help="scene-building processes")
    p.add_argument("--seed", type=fmt.non_negative_int, default=0, help="dataset seed")
    p.add_argument(
        "--split",
        choices=["train", "val", "test"],
        default="train",
        help="train (training objects; every tenth scene marked val), val (ycb-val, the novel objects "
        "for choosing a model) or test (ycb-test, the novel objects of the benchmark)",
    )
    p.add_argument(
        "--label-points",
        type=fmt.positive_int,
        default=1000,
        help="surface points sampled per object for its labels",
    )
    p.add_argument(
        "--label-approaches",
        type=fmt.positive_int,
        default=12,
        help="approach directions per contact pair for the labels",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = command("eval-offline", cmd_eval_offline)
    p.add_argument("--data", required=True, help="dataset folder (hggd-sim dataset --out)")
    p.add_argument(
        "--split",
        default="test",
        help="the scenes marked train, val or test (a dataset of --split val or test marks all of its)",
    )
    p.add_argument("--policy", default=DEMO_POLICY, help=policy_help)
    p.add_argument("--seed", type=fmt.non_negative_int, default=0, help="seed of the detector's rng")
    p.add_argument("--json", action="store_true", help="print a JSON object with cr, cfr, as")

    p = command("train", cmd_train)
    p.add_argument("config", help="training TOML, or the name of one in train/ (e.g. hggd-1)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a field of the file by its dotted name, the value a TOML literal "
        "(train.lr=1e-3, model.fusion=false, data='[\"data/a\"]'); repeatable",
    )
    p.add_argument(
        "--out", help="run folder: last.pt, model.pt, losses.csv, train.json (default: the file's out)"
    )
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")

    p = command("train-curve", cmd_train_curve)
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folders of hggd-sim train (RUN/curve.csv)")
    p.add_argument("--plot", metavar="PNG", help="also draw validation loss, CR, CFR and AS against the step")
    p.add_argument("--markdown", action="store_true", help="print one markdown table (for a model card)")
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
