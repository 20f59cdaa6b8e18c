"""Benchmark: what running CoACD in a child process costs per decomposition.

CoACD runs in a fresh interpreter (:mod:`hggd_sim.objects.coacd_process`) so that a crash
or a hang costs one mesh. For a cube and an L-shaped bar it times, median and fastest of
``--repeats`` calls:

- ``in process``: :func:`coacd_parts` called here (CoACD already imported);
- ``child``: the same through :func:`run_isolated`, as a cache miss pays it;
- ``child, no-op``: a child whose worker returns the mesh at once: the start, the imports
  and the file transfer alone;
- ``cache hit``: :func:`decompose` on a stored entry, as a run pays it (no child).

Run: ``python experiments/bench_decompose_isolation.py [--repeats 5]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np


def echo(vertices: np.ndarray, faces: np.ndarray, **_) -> list[np.ndarray]:
    """The no-op worker (run in the child, imported from this file by name)."""
    return [vertices]


def _timed(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), min(times)


def main() -> None:
    import trimesh

    from hggd_sim.objects.coacd_process import coacd_parts, run_isolated
    from hggd_sim.objects.decompose import DecompositionParams, decompose, run_coacd, store
    from hggd_sim.objects.prepare import prepare_mesh

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="calls per case")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")

    bar = trimesh.creation.box((0.02, 0.06, 0.02))
    bar.apply_translation((-0.02, 0.02, 0.0))
    shapes = {
        "cube": trimesh.creation.box((0.04, 0.04, 0.04)),
        "L-bar": trimesh.boolean.union([trimesh.creation.box((0.06, 0.02, 0.02)), bar], engine="manifold"),
    }
    params = DecompositionParams()
    kwargs = {k: getattr(params, k) for k in ("threshold", "max_convex_hull", "mcts_iterations")}
    kwargs |= {k: getattr(params, k) for k in ("preprocess_resolution", "decimate", "max_ch_vertex")}
    kwargs |= {"seed": params.seed, "preprocess_mode": params.preprocess_mode}
    no_op = f"{Path(__file__).stem}:echo"

    print(
        f"# bench_decompose_isolation on {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, python {platform.python_version()}, {args.repeats} repeats"
    )
    print(f"{'mesh':8s} {'case':14s} {'median s':>9s} {'min s':>7s}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, raw in shapes.items():
            mesh = prepare_mesh(raw, name, name, "bench")
            v, f = mesh.vertices, mesh.faces
            coacd_parts(v, f, **kwargs)  # imports CoACD here before timing
            hulls = run_coacd(mesh, params)
            store(mesh, params, hulls, Path(tmp))
            cases = {
                "in process": lambda v=v, f=f: coacd_parts(v, f, **kwargs),
                "child": lambda v=v, f=f, n=name: run_isolated(v, f, n, kwargs),
                "child, no-op": lambda v=v, f=f, n=name: run_isolated(v, f, n, kwargs, worker=no_op),
                "cache hit": lambda m=mesh: decompose(m, params, Path(tmp)),
            }
            for case, fn in cases.items():
                median, fastest = _timed(fn, args.repeats)
                print(f"{name:8s} {case:14s} {median:9.3f} {fastest:7.3f}")


if __name__ == "__main__":
    main()
