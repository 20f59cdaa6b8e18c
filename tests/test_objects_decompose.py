"""The CoACD decomposition cache: keys, lookups, robustness, the batch build."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hggd_sim.objects import decompose
from hggd_sim.objects.cache_build import build_cache
from hggd_sim.objects.decompose import (
    DecompositionParams,
    hull_excess_m,
    lookup,
    mesh_outside_hulls_m,
)
from hggd_sim.objects.prepare import prepare_mesh
from hggd_sim.objects.source import ObjectSource


def _l_shape() -> trimesh.Trimesh:
    a = trimesh.creation.box((0.06, 0.02, 0.02))
    b = trimesh.creation.box((0.02, 0.06, 0.02))
    b.apply_translation((-0.02, 0.02, 0.0))
    return trimesh.boolean.union([a, b], engine="manifold")


def test_decomposes_a_concave_shape_and_caches_it(tmp_path, monkeypatch):
    mesh = prepare_mesh(_l_shape(), "L", "L", "t")
    params = DecompositionParams()
    hulls = decompose.decompose(mesh, params, tmp_path)
    assert len(hulls) >= 2
    total = sum(trimesh.convex.convex_hull(h).volume for h in hulls)
    assert total == pytest.approx(mesh.volume_m3, rel=0.15)

    def fail(*_):
        raise AssertionError("CoACD ran although the entry was cached")

    monkeypatch.setattr(decompose, "run_coacd", fail)
    again = decompose.decompose(mesh, params, tmp_path)
    assert len(again) == len(hulls)
    assert all(np.allclose(a, b, atol=1e-6) for a, b in zip(again, hulls))


def test_key_covers_content_and_every_parameter(tmp_path):
    mesh = prepare_mesh(trimesh.creation.box((0.05, 0.05, 0.05)), "b", "b", "t")
    params = DecompositionParams()
    decompose.decompose(mesh, params, tmp_path)
    assert lookup(mesh, params, [tmp_path]) is not None
    assert lookup(mesh, DecompositionParams(threshold=0.05), [tmp_path]) is None
    assert lookup(mesh, DecompositionParams(max_ch_vertex=64), [tmp_path]) is None
    assert lookup(mesh, DecompositionParams(preprocess_mode="auto"), [tmp_path]) is None
    # Entries written before preprocess_mode existed (CoACD's "auto"), such as the
    # committed ones of the earlier defaults, keep their key.
    earlier = DecompositionParams(threshold=0.08, max_convex_hull=16, preprocess_mode="auto")
    assert earlier.key() == "a8bbe819d0"
    other = prepare_mesh(trimesh.creation.box((0.05, 0.05, 0.051)), "b", "b", "t")
    assert lookup(other, params, [tmp_path]) is None


def test_hull_excess_measures_how_far_the_hulls_stand_outside_the_mesh(tmp_path):
    mesh = prepare_mesh(_l_shape(), "L", "L", "t")
    # One hull over the whole L spans its inner corner. The middle of that face,
    # (0.01, 0.03), is 20 mm from both inner walls (x = -0.01 and y = 0.01).
    single = hull_excess_m(mesh, [mesh.vertices], samples=50_000)
    assert single.max() == pytest.approx(0.02, abs=1e-3)
    assert np.median(single) < 1e-4  # the rest of that hull lies on the mesh
    parts = hull_excess_m(mesh, decompose.decompose(mesh, DecompositionParams(), tmp_path), samples=50_000)
    assert np.percentile(parts, 99) < 1e-3 and parts.max() < 0.5 * single.max()
    box = prepare_mesh(trimesh.creation.box((0.05, 0.04, 0.03)), "b", "b", "t")
    assert hull_excess_m(box, [box.vertices], samples=20_000).max() < 1e-6


def test_mesh_outside_hulls_measures_where_the_hulls_cut_inside_the_mesh():
    # A 40 mm cube in a 36 mm cube's hull: the faces stand 2 mm outside it, the corners
    # sqrt(3) x 2 = 3.5 mm; the cube in its own hull stands nowhere outside.
    box = prepare_mesh(trimesh.creation.box((0.04, 0.04, 0.04)), "b", "b", "t")
    inner = trimesh.creation.box((0.036, 0.036, 0.036)).vertices
    out = mesh_outside_hulls_m(box, [inner], samples=50_000)
    assert np.median(out) == pytest.approx(0.002, abs=3e-4)
    assert out.max() == pytest.approx(0.0035, abs=6e-4)
    assert mesh_outside_hulls_m(box, [box.vertices], samples=20_000).max() == 0.0
    # Hulls that stand outside the mesh do not count in this direction.
    outer = trimesh.creation.box((0.05, 0.05, 0.05)).vertices
    assert mesh_outside_hulls_m(box, [outer], samples=20_000).max() == 0.0


def test_corrupt_entry_is_a_miss_not_a_crash(tmp_path):
    mesh = prepare_mesh(trimesh.creation.box((0.05, 0.05, 0.05)), "b", "b", "t")
    params = DecompositionParams()
    path = decompose.store(mesh, params, [mesh.vertices], tmp_path)
    path.write_bytes(b"truncated")
    assert lookup(mesh, params, [tmp_path]) is None
    hulls = decompose.decompose(mesh, params, tmp_path)  # rebuilt and rewritten
    assert len(hulls) == 1 and lookup(mesh, params, [tmp_path]) is not None


def test_flat_hulls_become_thin_slabs_and_lines_are_dropped(tmp_path):
    """CoACD returns a zero-thickness disc for some thin cup floors (wide_009_cup); Qhull and
    MuJoCo cannot give it a volume, so it is thickened about its plane, from CoACD and from
    an old cache entry alike."""
    ang = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    disc = np.stack([0.04 * np.cos(ang), 0.04 * np.sin(ang), np.full(32, -0.02)], 1)
    tilt = trimesh.transformations.rotation_matrix(0.7, [1, 1, 0])[:3, :3]
    slab = decompose.solid_hull(disc @ tilt.T)
    hull = trimesh.convex.convex_hull(slab)
    assert hull.volume == pytest.approx(np.pi * 0.04**2 * decompose.FLAT_THICKNESS_M, rel=0.02)
    np.testing.assert_allclose(slab.mean(axis=0), (disc @ tilt.T).mean(axis=0), atol=1e-12)
    line = np.outer(np.linspace(0, 0.05, 8), [1.0, 2.0, 0.5])
    cube = trimesh.creation.box((0.05, 0.05, 0.05)).vertices
    kept = decompose.solid_hulls([cube, line, disc])
    assert len(kept) == 2 and kept[0] is cube  # a real hull passes untouched
    mesh = prepare_mesh(trimesh.creation.box((0.05, 0.05, 0.05)), "b", "b", "t")
    params = DecompositionParams()
    decompose.store(mesh, params, [mesh.vertices, disc], tmp_path)
    hulls = decompose.decompose(mesh, params, tmp_path)
    assert len(hulls) == 2 and np.ptp(hulls[1][:, 2]) == pytest.approx(decompose.FLAT_THICKNESS_M)
    decompose.store(mesh, params, [line], tmp_path)
    with pytest.raises(decompose.MeshError, match="degenerate"):
        decompose.decompose(mesh, params, tmp_path)


def test_batch_build_skips_bad_meshes(tmp_path):
    good = tmp_path / "good.stl"
    trimesh.creation.box((0.04, 0.04, 0.04)).export(good)
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"")
    sources = [ObjectSource("good", "t", good), ObjectSource("bad", "t", bad)]
    report = build_cache(sources, DecompositionParams(), tmp_path / "cache", workers=1, progress=False)
    assert report.built == ["good"] and list(report.failed) == ["bad"]
    assert "empty" in report.failed["bad"]
    again = build_cache(sources, DecompositionParams(), tmp_path / "cache", workers=1, progress=False)
    assert again.built == [] and again.cached == ["good"]
