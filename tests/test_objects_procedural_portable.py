"""Procedural objects are the same prepared mesh, byte for byte, on every CPU.

Two checks: the generator run under numpy with its SIMD dispatch targets switched off (each
in a subprocess, as ``NPY_DISABLE_CPU_FEATURES`` is read at import), and the generator run in
process with numpy's transcendental functions moved by a few ulps, which is how CPUs differ
(SVML on AVX-512 against libm elsewhere) on machines this one cannot imitate.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types

import numpy as np
import pytest
import trimesh

from hggd_sim.objects import procedural
from hggd_sim.objects.prepare import GRID_M, grid_units, mesh_hash, prepare_mesh, prepare_source, snap_to_grid
from hggd_sim.objects.procedural import procedural_sources

FAMILIES = ("graspable", "wide")

#: Prints {"features": {name: enabled}, "hashes": {object: content hash}} for every object
#: of both default procedural sets; argv[1] names the features to report.
_CHILD = """
import json, sys
try:
    from numpy._core._multiarray_umath import __cpu_features__ as features
except ImportError:  # numpy 1.x
    from numpy.core._multiarray_umath import __cpu_features__ as features
from hggd_sim.objects.prepare import prepare_source
from hggd_sim.objects.procedural import procedural_sources
sources = [s for f in ("graspable", "wide") for s in procedural_sources(family=f)]
hashes = {s.name: prepare_source(s).content_hash for s in sources}
print(json.dumps({"features": {n: features.get(n) for n in sys.argv[1].split()}, "hashes": hashes}))
"""


def _cpu_module() -> types.ModuleType:
    try:
        from numpy._core import _multiarray_umath
    except ImportError:  # numpy 1.x
        from numpy.core import _multiarray_umath
    return _multiarray_umath


def feature_settings() -> list[str]:
    """``NPY_DISABLE_CPU_FEATURES`` values that change what numpy runs on this CPU: none,
    the AVX-512 targets, and every dispatch target (the build's baseline only). numpy refuses
    to disable a baseline feature, so only the dispatch targets this CPU has are named."""
    cpu = _cpu_module()
    found = [f for f in cpu.__cpu_dispatch__ if cpu.__cpu_features__.get(f)]
    avx512 = [f for f in found if f.startswith(("AVX512", "X86_V4"))]
    settings = ["", " ".join(avx512), " ".join(found)]
    return [s for i, s in enumerate(settings) if i == 0 or (s and s not in settings[:i])]


def _run_children(settings: list[str]) -> dict[str, dict]:
    env = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    children = {}
    for s in settings:
        child_env = dict(env, NPY_DISABLE_CPU_FEATURES=s) if s else env
        children[s] = subprocess.Popen(
            [sys.executable, "-c", _CHILD, s],
            env=child_env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    results = {}
    for s, child in children.items():
        out, err = child.communicate(timeout=120)
        assert child.returncode == 0, f"NPY_DISABLE_CPU_FEATURES={s!r}: {err[-2000:]}"
        results[s] = json.loads(out.strip().splitlines()[-1])
    return results


def test_hashes_equal_with_simd_targets_disabled():
    settings = feature_settings()
    if len(settings) < 2:
        pytest.skip("numpy dispatches no SIMD target on this CPU: nothing to switch off")
    results = _run_children(settings)
    default = results[""]["hashes"]
    assert len(default) == procedural.DEFAULT_COUNT + procedural.DEFAULT_WIDE_COUNT
    for s in settings[1:]:
        # The setting took effect: numpy only warns about names it cannot disable.
        assert not any(results[s]["features"].values()), (s, results[s]["features"])
        differ = sorted(n for n, h in results[s]["hashes"].items() if default.get(n) != h)
        assert not differ, f"NPY_DISABLE_CPU_FEATURES={s!r} changes {differ}"


def _jitter(values, rng: np.random.Generator, max_ulps: int):
    """``values`` each moved by up to ``max_ulps`` ulps either way (zeros stay exact)."""
    x = np.asarray(values, dtype=np.float64)
    steps = rng.integers(-max_ulps, max_ulps + 1, size=x.shape)
    out = x.copy()
    for k in range(1, max_ulps + 1):
        out = np.where(steps >= k, np.nextafter(out, np.inf), out)
        out = np.where(steps <= -k, np.nextafter(out, -np.inf), out)
    out = np.where(x == 0, x, out)
    return out if out.ndim else float(out)


class _UlpNoisyNumpy:
    """numpy, except that functions it dispatches to CPU-specific SIMD code (SVML on AVX-512)
    return results moved by a few ulps. Stands in for ``procedural.np``; trimesh's own calls
    and the ``**`` operator are not affected."""

    NOISY = ("power", "arccos", "arcsin", "arctan2", "sin", "cos", "exp", "log")

    def __init__(self, rng: np.random.Generator, max_ulps: int = 4):
        self._rng, self._max_ulps = rng, max_ulps

    def __getattr__(self, name):
        value = getattr(np, name)
        if name not in self.NOISY:
            return value
        return lambda *args, **kwargs: _jitter(value(*args, **kwargs), self._rng, self._max_ulps)


def test_hashes_survive_last_bit_noise_in_the_generators_math(monkeypatch):
    sources = [s for f in FAMILIES for s in procedural_sources(family=f)]
    clean_raw = {s.name: s.load_raw().vertices.copy() for s in sources}
    reference = {s.name: prepare_source(s) for s in sources}
    monkeypatch.setattr(procedural, "np", _UlpNoisyNumpy(np.random.default_rng(2026)))
    noisy = set()
    for trial in range(3):
        for source in sources:
            raw = source.load_raw()
            same_shape = raw.vertices.shape == clean_raw[source.name].shape
            if not same_shape or not np.array_equal(raw.vertices, clean_raw[source.name]):
                noisy.add(source.name.split("_", 2)[2])
            mesh = prepare_mesh(raw, source.label, source.name, source.set_name)
            ref = reference[source.name]
            assert mesh.content_hash == ref.content_hash, (trial, source.name)
            assert np.array_equal(mesh.vertices, ref.vertices) and np.array_equal(mesh.faces, ref.faces)
    # The noise reached the shapes that CPUs were seen to disagree on.
    assert {"superquadric", "bowl"} <= noisy, noisy


def test_prepared_vertices_lie_on_the_grid_and_the_hash_sees_one_step():
    source = procedural_sources(4)[1]
    mesh = prepare_source(source)
    units = grid_units(mesh.vertices)
    assert np.array_equal(units * GRID_M, mesh.vertices)
    assert np.allclose(mesh.trimesh().center_mass, 0.0, atol=GRID_M)
    moved = mesh.vertices.copy()
    moved[0, 2] += GRID_M
    assert mesh_hash(moved, mesh.faces) != mesh.content_hash
    assert mesh_hash(mesh.vertices, mesh.faces[:, [1, 2, 0]]) != mesh.content_hash
    with pytest.raises(ValueError, match="GRID_M"):
        mesh_hash(mesh.vertices + GRID_M / 3, mesh.faces)


def test_noise_near_zero_leaves_the_hash_unchanged():
    # float32 keeps 1e-19 and 2e-19 apart; the grid does not.
    cylinder = trimesh.creation.cylinder(radius=0.03, height=0.08, sections=32)
    a = prepare_mesh(cylinder, "a")
    shifted = cylinder.vertices + np.where(np.abs(cylinder.vertices) < 1e-12, 1e-19, 0.0)
    b = prepare_mesh(trimesh.Trimesh(shifted, cylinder.faces, process=False), "b")
    assert a.content_hash == b.content_hash
    assert snap_to_grid(np.array([1e-19, -1e-19, 0.4 * GRID_M])).tolist() == [0.0, 0.0, 0.0]
