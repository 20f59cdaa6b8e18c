"""The environment's overhead per attempt over the benchmark's own episode loop.

Runs the same episodes (same task, policy and episode seeds) twice each way, alternating:
through :func:`hggd_sim.protocol.episode.run_episode` (what ``hggd-sim run`` does) and
through :class:`hggd_sim.env.ClutterEnv` driven by the same detector (observation dict,
action, privileged view off or on). Prints the wall time per attempt of each and the
overhead, with the CPU it ran on.

    python experiments/bench_env.py [--task pile] [--policy antipodal] [--episodes 2] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from hggd_sim.detectors.registry import load_policy, make_detector  # noqa: E402
from hggd_sim.env import ClutterEnv, observation_from  # noqa: E402
from hggd_sim.protocol.episode import EpisodeSetup, run_episode  # noqa: E402
from hggd_sim.protocol.store import episode_seed  # noqa: E402
from hggd_sim.scene.generate import ObjectPool  # noqa: E402
from hggd_sim.task import load_task  # noqa: E402


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def bench_run(setup: EpisodeSetup, seed: int, episodes: int) -> tuple[float, list]:
    rows: list = []
    t0 = time.perf_counter()
    for i in range(episodes):
        run_episode(setup, i, episode_seed(seed, i), rows.append)
    return time.perf_counter() - t0, [(r.outcome, r.object_name) for r in rows]


def bench_env(env: ClutterEnv, detector, episodes: int) -> tuple[float, list]:
    rows: list = []
    t0 = time.perf_counter()
    for i in range(episodes):
        ts = env.reset(episode=i)
        while not ts.last():
            ts = env.step(detector.detect(observation_from(ts.observation), env.policy_rng))
            rows.append((env.last_attempt.record.outcome, env.last_attempt.record.object_name))
    return time.perf_counter() - t0, rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="pile")
    p.add_argument("--policy", default="antipodal")
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args()
    task, policy = load_task(args.task), load_policy(args.policy)
    detector = make_detector(policy)
    setup = EpisodeSetup(task, policy.name, detector, ObjectPool.from_recipe(task.scene))
    envs = {
        "env": ClutterEnv(task, seed=args.seed, policy=policy.name),
        "env privileged": ClutterEnv(task, seed=args.seed, privileged=True, policy=policy.name),
    }
    times: dict[str, list[float]] = {"run_episode": [], **{k: [] for k in envs}}
    reference = None
    for _ in range(args.repeats):
        wall, rows = bench_run(setup, args.seed, args.episodes)
        times["run_episode"].append(wall)
        reference = rows
        for name, env in envs.items():
            wall, env_rows = bench_env(env, detector, args.episodes)
            times[name].append(wall)
            if env_rows != reference:
                raise SystemExit(f"{name}: the attempts differ from run_episode's")
    attempts = len(reference)
    base = min(times["run_episode"]) / attempts
    print(f"CPU: {cpu_name()} ({os.cpu_count()} cores); task {task.name}, policy {policy.name}, ", end="")
    print(f"{args.episodes} episodes from seed {args.seed}, {attempts} attempts, best of {args.repeats}")
    print(f"{'loop':<16} {'s / attempt':>12} {'overhead':>9}")
    for name, walls in times.items():
        per = min(walls) / attempts
        print(f"{name:<16} {per:>12.3f} {100 * (per / base - 1):>8.1f}%")
    print("(wall time per attempt including the scene build; same outcomes and objects each way)")


if __name__ == "__main__":
    main()
