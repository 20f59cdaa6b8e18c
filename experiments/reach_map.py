"""Map where the UR5e reaches a grasp and where the camera sees the table: the workspace.

    python experiments/reach_map.py [--task pile] [--z 0.03] [--step 0.05]

The task's scene is built at seed 0 and its objects parked, so only the table, the robot at
home and the camera are left. On a grid over the table, each cell is planned with the
executor's own planner (IK at every waypoint of transit, descent, approach and lift, and
the kinematic collision check; :meth:`hggd_sim.robot.execute.GraspExecutor.plan`):

* straight down at 4 yaws of the closing axis (0, 45, 90, 135 degrees);
* tilted 30 degrees from straight down towards 8 azimuths (every 45 degrees).

A cell prints ``D/T`` + a mark: D straight-down yaws reached (of 4), T tilted approaches
reached (of 8), and ``.`` where the camera sees the table top there, ``o`` where it does
not (outside the image, or hidden). Cells inside the detectors' default workspace polygon
(:class:`hggd_sim.detectors.filters.ExecutionLimits`) are bracketed; the last line says
whether every cell in it is reached straight down at every yaw and seen.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from hggd_sim.detectors.filters import ExecutionLimits, workspace_depth_m  # noqa: E402
from hggd_sim.grasp.codec import project, surface_depth_at  # noqa: E402
from hggd_sim.grasp.frames import top_down_grasp  # noqa: E402
from hggd_sim.protocol.stepper import execution_options  # noqa: E402
from hggd_sim.render.observer import Observer  # noqa: E402
from hggd_sim.robot.execute import GraspExecutor  # noqa: E402
from hggd_sim.scene.generate import ObjectPool, build_scene  # noqa: E402
from hggd_sim.scene.names import TABLE_TOP_Z  # noqa: E402
from hggd_sim.task import load_task  # noqa: E402
from hggd_sim.transforms import apply, invert  # noqa: E402

YAWS_DEG = (0.0, 45.0, 90.0, 135.0)
TILT_DEG = 30.0
AZIMUTHS_DEG = tuple(range(0, 360, 45))


def tilted(T: np.ndarray, tilt_deg: float, azimuth_deg: float) -> np.ndarray:
    """T with its approach turned ``tilt_deg`` from straight down towards the world azimuth."""
    az = np.radians(azimuth_deg)
    axis = np.array([-np.sin(az), np.cos(az), 0.0])
    out = T.copy()
    out[:3, :3] = Rotation.from_rotvec(axis * np.radians(tilt_deg)).as_matrix() @ T[:3, :3]
    return out


def table_seen(depth_m: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray, xy: np.ndarray) -> bool:
    """Whether the table top at ``xy`` is inside the image and not hidden (2 cm tolerance)."""
    p = apply(invert(T_world_camera), np.array([[xy[0], xy[1], TABLE_TOP_Z]]))
    if p[0, 2] <= 0.0:
        return False
    u, v = project(p, K)
    return abs(float(surface_depth_at(depth_m, u, v)[0]) - p[0, 2]) < 0.02


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pile")
    parser.add_argument("--z", type=float, default=0.03, help="grasp centre height above the table, m")
    parser.add_argument("--step", type=float, default=0.05, help="grid spacing, m")
    args = parser.parse_args()

    task = load_task(args.task)
    scene = build_scene(task.scene, 0, ObjectPool.from_recipe(task.scene))
    for i in range(len(scene.objects)):
        scene.remove_object(i)
    mujoco.mj_forward(scene.model, scene.data)
    with Observer(scene) as observer:
        obs = observer.observe()
    executor = GraspExecutor(scene.model, scene.robot, execution_options(task))
    limits = ExecutionLimits()

    xs = np.round(np.arange(-0.55, 0.35 + 1e-9, args.step), 3)
    ys = np.round(np.arange(-0.45, 0.45 + 1e-9, args.step), 3)
    start = time.perf_counter()
    print(
        f"task {task.name}, grasp centre {args.z:.3f} m above the table; robot base at x = "
        f"{scene.robot.base_pos[0]:.2f} m; cell: straight-down yaws reached (of {len(YAWS_DEG)}) / "
        f"{TILT_DEG:.0f}-degree tilts reached (of {len(AZIMUTHS_DEG)}), . seen, o not seen; "
        "[ ] inside the workspace polygon"
    )
    print(" x \\ y " + "".join(f"{y:>9.2f}" for y in ys))
    inside_ok = inside_seen = True
    for x in xs:
        cells = []
        for y in ys:
            p = np.array([x, y, TABLE_TOP_Z + args.z])
            down = [top_down_grasp(p, np.radians(yaw)) for yaw in YAWS_DEG]
            tilts = [tilted(top_down_grasp(p), TILT_DEG, az) for az in AZIMUTHS_DEG]
            d = sum(executor.plan(scene.data, T, 0.05).plan is not None for T in down)
            t = sum(executor.plan(scene.data, T, 0.05).plan is not None for T in tilts)
            seen = table_seen(obs.depth_m, obs.K, obs.T_world_camera, p[:2])
            inside = bool(workspace_depth_m(p[:2], limits)[0] >= -1e-9)
            if inside:
                inside_ok &= d == len(YAWS_DEG)
                inside_seen &= seen
            text = f"{d}/{t}{'.' if seen else 'o'}"
            cells.append(f"[{text}]" if inside else f" {text} ")
        print(f"{x:6.2f} " + "".join(f"{c:>9s}" for c in cells), flush=True)
    vertices = ", ".join(f"({x:.2f}, {y:.2f})" for x, y in limits.workspace_xy_m)
    print(
        f"workspace polygon {vertices}: "
        f"every grid cell reached straight down at every yaw: {'yes' if inside_ok else 'NO'}; "
        f"every grid cell seen: {'yes' if inside_seen else 'NO'}"
    )
    plans = len(xs) * len(ys) * (len(YAWS_DEG) + len(AZIMUTHS_DEG))
    print(f"{plans} plans in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
