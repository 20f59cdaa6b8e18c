"""Benchmark: clutter-clearing episodes of the baselines on the novel (ycb-test) objects.

Targets (issue: executing grasps): ``oracle`` on pile and packed reaches a grasp success
rate and a declutter rate of at least 90 %; one attempt's execution (motion + physics) takes
at most 1 s median and one 8-object oracle episode at most 20 s median, recording off.
``antipodal`` and ``random`` run on the same seeds for comparison.

Run: ``python experiments/bench_episodes.py [--episodes 20] [--policies oracle,antipodal,random]``
Results go to ``experiments/results/bench_episodes/<task>-<policy>/`` (resumable).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from hggd_sim.detectors.registry import load_policy  # noqa: E402
from hggd_sim.paths import EXPERIMENTS_DIR  # noqa: E402
from hggd_sim.protocol.run import RunRequest, run  # noqa: E402
from hggd_sim.task import load_task  # noqa: E402


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:5.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--tasks", default="pile,packed")
    parser.add_argument("--policies", default="oracle,antipodal,random")
    parser.add_argument("--objects", default="ycb-test")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=EXPERIMENTS_DIR / "results" / "bench_episodes")
    args = parser.parse_args()

    rows = []
    for task_name in args.tasks.split(","):
        task = load_task(task_name).with_objects(args.objects)
        for policy_name in args.policies.split(","):
            out = args.out / f"{task_name}-{policy_name}"
            request = RunRequest(task, load_policy(policy_name), args.episodes, args.seed, out, resume=True)
            summary = run(request).to_dict()
            episodes = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
            attempts = [json.loads(x) for x in (out / "attempts.jsonl").read_text().splitlines()]
            execution = [a["execution_s"] for a in attempts if a["execution_s"] is not None]
            rows.append(
                (
                    task_name,
                    policy_name,
                    summary,
                    statistics.median(e["wall_s"] for e in episodes),
                    statistics.median(execution) if execution else None,
                )
            )

    print(
        f"# bench_episodes: {args.episodes} episodes per cell, objects {args.objects}, run seed {args.seed}"
    )
    print(
        "| task | policy | episodes | attempts | success % (95 % CI) | completion % | declutter % "
        "| median attempt exec s | median episode s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for task_name, policy_name, s, episode_s, exec_s in rows:
        lo, hi = s["grasp_success_rate_ci95"]
        exec_text = "-" if exec_s is None else f"{exec_s:.2f}"
        print(
            f"| {task_name} | {policy_name} | {s['episodes']} | {s['attempts']} | "
            f"{_pct(s['grasp_success_rate'])} ({100 * lo:.0f}-{100 * hi:.0f}) | "
            f"{_pct(s['completion_rate'])} | "
            f"{_pct(s['declutter_rate'])} | {exec_text} | {episode_s:.1f} |"
        )
    print("\nOutcomes per cell:")
    for task_name, policy_name, s, _, _ in rows:
        counts = ", ".join(f"{k} {v}" for k, v in s["outcomes"].items() if v)
        print(f"- {task_name}/{policy_name}: {counts}")


if __name__ == "__main__":
    main()
