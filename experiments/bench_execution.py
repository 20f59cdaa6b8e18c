"""Benchmark grasp execution: wall time of one attempt, IK time, physics speed.

    python experiments/bench_execution.py [--attempts 10] [--seed 0]

Attempts run on the robot layer's box scene (a 5 x 5 x 8 cm, 0.15 kg box on a table, see
:mod:`hggd_sim.robot.box_scene`), each from the same settled state, with a top-down grasp
at a random closing direction and a few millimetres of random offset. An attempt is
planning (IK + collision checks) plus physics (transit, approach, close, lift, 1 s hold);
detection is not part of it. Returning home and removing the object are timed apart.
Physics speed is measured on the box scene and on a scene with 8 boxes, where a few more
attempts grasp one box each.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

if importlib.util.find_spec("hggd_sim") is None:  # run from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402

from hggd_sim.grasp.frames import (
    pinch_pose_from_grasp,  # noqa: E402
    top_down_grasp,  # noqa: E402
)
from hggd_sim.protocol.outcomes import Outcome  # noqa: E402
from hggd_sim.protocol.success import SuccessRule  # noqa: E402
from hggd_sim.robot.box_scene import BoxSpec, box_scene  # noqa: E402
from hggd_sim.robot.execute import GraspExecutor  # noqa: E402
from hggd_sim.robot.reset import remove_object, return_home  # noqa: E402

#: The default success rule classifies the measured attempts.
RULE = SuccessRule()


def steps_per_second(model: mujoco.MjModel, data: mujoco.MjData, steps: int = 2000) -> float:
    start = time.perf_counter()
    mujoco.mj_step(model, data, steps)
    return steps / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--attempts", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)

    start = time.perf_counter()
    model, settled = box_scene()
    build_scene_s = time.perf_counter() - start
    start = time.perf_counter()
    executor = GraspExecutor(model)
    build_executor_s = time.perf_counter() - start

    data = mujoco.MjData(model)
    pristine = (
        model.geom_contype.copy(),
        model.geom_conaffinity.copy(),
        model.body_gravcomp.copy(),
    )
    rows = []
    for _ in range(args.attempts):
        mujoco.mj_copyData(data, model, settled)
        centre = np.array([*rng.uniform(-0.005, 0.005, 2), 0.06])
        grasp = top_down_grasp(centre, rng.uniform(-np.pi / 2, np.pi / 2))
        steps_before = data.time
        wall = time.perf_counter()
        result = executor.execute(data, grasp, width_m=0.05)
        wall = time.perf_counter() - wall
        steps = (data.time - steps_before) / model.opt.timestep
        home = time.perf_counter()
        if RULE.classify(result).outcome == Outcome.SUCCESS:
            remove_object(model, data, executor.handles, result.object_index)
        reached = return_home(executor, data)
        home = time.perf_counter() - home
        rows.append((wall, result.planning_s, result.execution_s, steps, home, result, reached))
        # Undo the removal (a model change) for the next attempt.
        model.geom_contype[:], model.geom_conaffinity[:], model.body_gravcomp[:] = pristine

    # IK: the grasp pose from home, and one 2 cm waypoint step.
    ik_times, ik_iters, step_times = [], [], []
    for _ in range(200):
        T = pinch_pose_from_grasp(
            top_down_grasp(
                np.array([*rng.uniform(-0.15, 0.15, 2), rng.uniform(0.02, 0.2)]),
                rng.uniform(-np.pi / 2, np.pi / 2),
            )
        )
        t = time.perf_counter()
        r = executor.ik.solve(T, executor.home_q)
        ik_times.append(time.perf_counter() - t)
        ik_iters.append(r.iterations)
        T2 = T.copy()
        T2[2, 3] += 0.02
        t = time.perf_counter()
        executor.ik.solve(T2, r.q)
        step_times.append(time.perf_counter() - t)

    mujoco.mj_copyData(data, model, settled)
    sps_box = steps_per_second(model, data)
    boxes = [
        BoxSpec(half_size_m=(0.02, 0.025, 0.03 + 0.005 * i), xy_m=(x, y), yaw_rad=0.3 * i)
        for i, (x, y) in enumerate(
            [(-0.1, -0.1), (0.0, -0.1), (0.1, -0.1), (-0.1, 0.0), (0.1, 0.0), (-0.1, 0.1)]
            + [(0.0, 0.1), (0.1, 0.1)]
        )
    ]
    model8, settled8 = box_scene(boxes)
    executor8 = GraspExecutor(model8)
    data8 = mujoco.MjData(model8)
    walls8, outcomes8 = [], []
    for i in rng.permutation(len(boxes))[: max(1, args.attempts // 2)]:
        mujoco.mj_copyData(data8, model8, settled8)
        box = boxes[i]
        top = 2 * box.half_size_m[2]
        # Close across the box's 4 cm side, 2 cm below its top.
        grasp = top_down_grasp(np.array([*box.xy_m, top - 0.02]), box.yaw_rad)
        wall = time.perf_counter()
        result = executor8.execute(data8, grasp, width_m=2 * box.half_size_m[0])
        walls8.append(time.perf_counter() - wall)
        outcomes8.append(RULE.classify(result).outcome.value)
    mujoco.mj_copyData(data8, model8, settled8)
    sps_8 = steps_per_second(model8, data8)

    walls = np.array([r[0] for r in rows])
    outcomes = [RULE.classify(r[5]).outcome.value for r in rows]
    sim_s = np.array([r[5].sim_time_s for r in rows])
    print(f"scene build {build_scene_s:.2f} s, executor build (IK model) {build_executor_s:.2f} s")
    print()
    print(
        f"{'attempt':>8} {'outcome':>10} {'wall s':>8} {'plan s':>8} {'phys s':>8} "
        f"{'sim s':>6} {'steps/s':>8} {'home s':>7}"
    )
    for i, (wall, plan_s, exec_s, steps, home, result, reached) in enumerate(rows):
        print(
            f"{i:>8} {RULE.classify(result).outcome.value:>10} {wall:>8.3f} {plan_s:>8.3f} {exec_s:>8.3f} "
            f"{result.sim_time_s:>6.2f} {steps / exec_s:>8.0f} {home:>7.3f}"
            + ("" if reached else "  (home not reached)")
        )
    print()
    print("| metric | value |")
    print("|---|---|")
    print(f"| attempts | {len(rows)} |")
    print(f"| success | {outcomes.count('success')}/{len(rows)} |")
    print(f"| attempt wall time, median | {np.median(walls):.3f} s |")
    print(f"| attempt wall time, mean | {walls.mean():.3f} s |")
    print(f"| attempt planning (IK + checks), median | {np.median([r[1] for r in rows]):.3f} s |")
    print(f"| attempt sim time, median | {np.median(sim_s):.2f} s |")
    print(f"| return home (+ removal), median | {np.median([r[4] for r in rows]):.3f} s |")
    print(
        f"| IK solve from home, median / p90 | {1e3 * np.median(ik_times):.2f} / "
        f"{1e3 * np.percentile(ik_times, 90):.2f} ms ({np.median(ik_iters):.0f} iterations) |"
    )
    print(f"| IK solve, 2 cm waypoint step, median | {1e3 * np.median(step_times):.2f} ms |")
    print(f"| attempts on 8 boxes: success | {outcomes8.count('success')}/{len(outcomes8)} |")
    print(f"| attempt wall time on 8 boxes, median | {np.median(walls8):.3f} s |")
    print(f"| physics, box scene | {sps_box:,.0f} steps/s |")
    print(f"| physics, 8 boxes | {sps_8:,.0f} steps/s |")


if __name__ == "__main__":
    main()
