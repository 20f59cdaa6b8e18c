"""Benchmark: memory of a long run in one process (it must not grow with episodes).

Runs N episodes of a task and policy back to back in this process, as a worker of
``hggd-sim run`` or ``hggd-sim experiment`` does, and prints the resident memory after
every tenth episode. Linux only (reads /proc/self/statm).

Run: ``python experiments/bench_memory.py [--episodes 100] [--task packed] [--policy random]``
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from hggd_sim.detectors.registry import load_policy, make_detector  # noqa: E402
from hggd_sim.protocol.episode import EpisodeSetup, run_episode  # noqa: E402
from hggd_sim.protocol.store import episode_seed  # noqa: E402
from hggd_sim.scene.generate import ObjectPool  # noqa: E402
from hggd_sim.task import load_task  # noqa: E402


def rss_mib() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--task", default="packed")
    parser.add_argument("--policy", default="random")
    parser.add_argument("--objects", default="ycb-test")
    args = parser.parse_args()

    task = load_task(args.task).with_objects(args.objects)
    policy = load_policy(args.policy)
    setup = EpisodeSetup(task, policy.name, make_detector(policy), ObjectPool.from_recipe(task.scene))
    start = time.perf_counter()
    rows = []
    for i in range(args.episodes):
        run_episode(setup, i, episode_seed(0, i), lambda _: None)
        if (i + 1) % 10 == 0 or i == 0:
            rows.append((i + 1, rss_mib(), time.perf_counter() - start))
    print(f"# bench_memory: {args.task}/{args.policy}, objects {args.objects}, one process")
    print("| episodes | RSS MiB | wall s |")
    print("|---|---|---|")
    for n, rss, wall in rows:
        print(f"| {n} | {rss:.0f} | {wall:.0f} |")
    later = [r for n, r, _ in rows if n >= 20]
    if len(later) >= 2:
        slope = np.polyfit([n for n, _, _ in rows if n >= 20], later, 1)[0]
        span = f"{min(later):.0f}-{max(later):.0f} MiB"
        print(f"\nRSS from episode 20 on: {span}, trend {slope:+.2f} MiB/episode")


if __name__ == "__main__":
    main()
