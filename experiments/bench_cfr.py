"""Why a detector's grasps collide: its colliding predictions on a dataset split, broken down.

For every prediction that the collision-free rate (CFR) counts as colliding, it reports which
gripper parts touch the true hulls, how deep the deepest part goes (the smallest shrink of
every box that clears it: 1, 2, 3, 5 mm), and whether the touched space was in sight of
the camera: sample points of the touching boxes that lie inside a hull are projected into
the view's depth image and counted as on the seen surface (within 3 mm of it), in front
of it, or behind it, where the camera could not see ("none sampled": no sample point is
inside a hull, for a touch of the table or one thinner than the 7 x 7 x 7 lattice of a box).

    python experiments/bench_cfr.py --data data/test --policy hggd [--scenes N]

The detector runs as in ``hggd-sim eval-offline`` (same rng per view), so the predictions
and the CFR are the offline evaluation's.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np

from hggd_sim.detectors.registry import load_policy, make_detector
from hggd_sim.grasp.gripper import GripperBoxes
from hggd_sim.grasp.gripper_collision import gripper_hull_collisions
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.labels.dataset import scene_dirs
from hggd_sim.labels.evaluate import restore_scene, scene_views
from hggd_sim.labels.offline_metrics import SceneGeometry, collision_free
from hggd_sim.scene import names
from hggd_sim.transforms import invert

SHRINKS_MM = (1, 2, 3, 5)
SURFACE_M = 0.003
#: Sample lattice per box (7 x 7 x 7 points spanning it).
LATTICE = np.stack(np.meshgrid(*(np.linspace(-1.0, 1.0, 7),) * 3, indexing="ij"), -1).reshape(-1, 3)


def part(name: str) -> str:
    """'right_follower_tip' -> 'follower'; palms stay 'palm'."""
    if name.startswith("palm"):
        return "palm"
    rest = name.split("_", 1)[1]  # drop the side
    return "follower" if rest.startswith("follower") else rest


def shrunk(boxes: GripperBoxes, by_m: float) -> GripperBoxes:
    return GripperBoxes(boxes.names, boxes.center, np.maximum(boxes.half_extent - by_m, 1e-4))


def where_touched(T, opening, hulls_eq, obs) -> Counter:
    """Sample points of the boxes inside some hull, counted by their place along the view ray."""
    boxes = ROBOTIQ_2F85.boxes(np.array([opening]))
    local = (boxes.center[0][:, None] + boxes.half_extent[0][:, None] * LATTICE).reshape(-1, 3)
    world = local @ T[:3, :3].T + T[:3, 3]
    inside = np.zeros(len(world), dtype=bool)
    for eq in hulls_eq:
        inside |= np.all(world @ eq[:, :3].T + eq[:, 3] <= 0.0, axis=1)
    if not inside.any():
        return Counter()
    T_cw = invert(obs.T_world_camera)
    cam = world[inside] @ T_cw[:3, :3].T + T_cw[:3, 3]
    uvw = cam @ obs.K.T
    h, w = obs.depth_m.shape
    u = np.clip(np.rint(uvw[:, 0] / uvw[:, 2]).astype(int), 0, w - 1)
    v = np.clip(np.rint(uvw[:, 1] / uvw[:, 2]).astype(int), 0, h - 1)
    behind = cam[:, 2] - obs.depth_m[v, u]
    counts = Counter()
    counts["behind"] = int(np.count_nonzero(behind > SURFACE_M))
    counts["surface"] = int(np.count_nonzero(np.abs(behind) <= SURFACE_M))
    counts["front"] = int(np.count_nonzero(behind < -SURFACE_M))
    return counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--policy", default="hggd")
    ap.add_argument("--scenes", type=int, default=0, help="first N scenes only (0: all)")
    args = ap.parse_args()
    from scipy.spatial import ConvexHull

    detector = make_detector(load_policy(args.policy))
    dirs = scene_dirs(Path(args.data), args.split)
    dirs = dirs[: args.scenes] if args.scenes else dirs
    t0 = time.perf_counter()
    n_pred = n_bad = n_views = 0
    parts, depth, where = Counter(), Counter(), Counter()
    free_if = Counter()
    for scene_dir in dirs:
        scene = restore_scene(scene_dir)
        k = int(json.loads((scene_dir / "scene.json").read_text())["index"])
        geometry = SceneGeometry.from_scene(scene)
        hulls_eq = [
            ConvexHull(h).equations for i in scene.active_indices() for h in scene.object_hulls_world(i)
        ]
        for _, obs, rng in scene_views(scene_dir, scene, k):
            pred = detector.detect(obs, rng)
            n_views += 1
            if len(pred) == 0:
                continue
            free = collision_free(pred, geometry, gripper=ROBOTIQ_2F85)
            T, width = pred.T_world_grasp, pred.width_m
            n_pred += len(pred)
            n_bad += int(np.count_nonzero(~free))
            openings = (width, np.full(len(pred), ROBOTIQ_2F85.max_width_m))
            cleared = free.copy()
            for lo, mm in zip((0, *SHRINKS_MM), SHRINKS_MM):
                ok = np.ones(len(pred), dtype=bool)
                for opening in openings:
                    boxes = shrunk(ROBOTIQ_2F85.boxes(opening), mm / 1000.0)
                    hit = gripper_hull_collisions(
                        T, width, geometry.hulls, names.TABLE_TOP_Z, boxes=boxes, gripper=ROBOTIQ_2F85
                    )
                    ok &= hit.collision_free
                free_if[mm] += int(np.count_nonzero(ok))
                depth[f"{lo}-{mm} mm"] += int(np.count_nonzero(ok & ~cleared))
                cleared |= ok
            depth[f"over {SHRINKS_MM[-1]} mm"] += int(np.count_nonzero(~cleared))
            touched = np.zeros((len(pred), len(ROBOTIQ_2F85.box_names)), dtype=bool)
            for opening in openings:
                touched |= gripper_hull_collisions(
                    T, width, geometry.hulls, names.TABLE_TOP_Z, opening_m=opening, gripper=ROBOTIQ_2F85
                ).colliding_boxes
            for g in np.flatnonzero(~free):
                parts.update({part(ROBOTIQ_2F85.box_names[b]) for b in np.flatnonzero(touched[g])})
                at = Counter()
                for opening in (width[g], ROBOTIQ_2F85.max_width_m):
                    at += where_touched(T[g], opening, hulls_eq, obs)
                where[max(at, key=at.get) if at else "none sampled"] += 1
    elapsed = time.perf_counter() - t0
    print(
        f"policy {args.policy} on {args.data} ({args.split}): {n_views} views, {n_pred} predictions, "
        f"CFR {1 - n_bad / max(n_pred, 1):.3f}, {elapsed:.0f} s"
    )
    print(f"\ncolliding predictions: {n_bad}")
    rows = [
        ("gripper part touching (a grasp may count for several)", parts),
        ("deepest penetration (smallest shrink of every box that clears it)", depth),
        ("where most of the touching samples lie along the view ray", where),
    ]
    for title, counter in rows:
        print(f"\n{title}")
        keys = counter if counter is depth else sorted(counter, key=lambda key: -counter[key])
        for key in keys:
            count = counter[key]
            print(f"  {key:24s} {count:5d}  {100.0 * count / max(n_bad, 1):5.1f} %")
    print("\nCFR if every gripper box were smaller by")
    for mm in SHRINKS_MM:
        print(f"  {mm} mm                    {free_if[mm] / max(n_pred, 1):.3f}")


if __name__ == "__main__":
    main()
