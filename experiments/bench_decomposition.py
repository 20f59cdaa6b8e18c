"""Benchmark: how closely the convex hulls follow each object's mesh.

The simulation collides with the hulls while the camera renders the mesh, so a hull that
bulges out of the mesh is geometry that no detector can see. For every object of a set and
for two CoACD settings (the defaults before and now, :class:`DecompositionParams`) it
prints the hull count and how far the hulls' outer surface stands outside the mesh
(:func:`hull_excess_m`: 90th and 99th percentile and maximum, millimetres), the other
direction, how far the mesh stands outside every hull (:func:`mesh_outside_hulls_m`,
"in" median and maximum: the object is smaller in the physics there), and, for the cups,
the foot ring's radius in the hulls against the mesh's (the 2F-85 opens 85.2 mm).

Decompositions come from the cache; a missing one is computed (CoACD, 20-80 s an object)
and its time printed.

Run: ``python experiments/bench_decomposition.py [--set ycb-test]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hggd_sim.objects.decompose import (
    EARLIER_DEFAULTS,
    DecompositionParams,
    decompose,
    hull_excess_m,
    lookup,
    mesh_outside_hulls_m,
)
from hggd_sim.objects.prepare import prepare_source
from hggd_sim.objects.sets import resolve_objects

VARIANTS = {
    "before": EARLIER_DEFAULTS,
    "now": DecompositionParams(),
}


def foot_radius_mm(points: np.ndarray, bounds: np.ndarray) -> float:
    """Largest distance from the vertical axis through the bounds' centre, over points in
    the lowest 5 mm of the object frame (a YCB cup stands on its foot along +z)."""
    centre = 0.5 * (bounds[0] + bounds[1])
    low = points[points[:, 2] < bounds[0][2] + 0.005]
    return 1000 * float(np.linalg.norm((low - centre)[:, :2], axis=1).max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", default="ycb-test", help="object-set spec")
    args = parser.parse_args()

    columns = ("hulls", "p90 mm", "p99 mm", "max mm", "in p50", "in max", "foot r mm", "coacd s")
    widths = (5, 7, 7, 7, 6, 6, 10, 8)
    header = " ".join(f"{c:>{w}s}" for c, w in zip(columns, widths, strict=True))
    print(f"{'object':24s} {'variant':7s} {header}")
    summary: dict[str, list[float]] = {name: [] for name in VARIANTS}
    for source in resolve_objects(args.set):
        mesh = prepare_source(source)
        for name, params in VARIANTS.items():
            cached = lookup(mesh, params) is not None
            t = time.perf_counter()
            hulls = decompose(mesh, params)
            seconds = "cached" if cached else f"{time.perf_counter() - t:.1f}"
            excess = 1000 * hull_excess_m(mesh, hulls)
            inward = 1000 * mesh_outside_hulls_m(mesh, hulls)
            summary[name].append(float(excess.max()))
            foot = ""
            if "cups" in mesh.name:
                bounds = mesh.trimesh().bounds
                hull_r = foot_radius_mm(np.vstack(hulls), bounds)
                foot = f"{hull_r:5.1f}/{foot_radius_mm(mesh.vertices, bounds):4.1f}"
            print(
                f"{mesh.name:24s} {name:7s} {len(hulls):5d} {np.percentile(excess, 90):7.1f} "
                f"{np.percentile(excess, 99):7.1f} {excess.max():7.1f} {np.median(inward):6.1f} "
                f"{inward.max():6.1f} {foot:>10s} {seconds:>8s}",
                flush=True,
            )
    print("\nfoot r: hulls/mesh. Median over objects of the largest excess (mm):")
    for name, values in summary.items():
        print(f"  {name:7s} {np.median(values):5.1f}  (worst {max(values):.1f})")


if __name__ == "__main__":
    main()
