"""Mesh preparation and the clear errors for bad input."""

from __future__ import annotations

import logging
import re

import numpy as np
import pytest
import trimesh

from hggd_sim.errors import MeshError
from hggd_sim.objects.library import load_objects
from hggd_sim.objects.mesh_dir import mesh_dir_sources
from hggd_sim.objects.prepare import prepare_mesh, prepare_source
from hggd_sim.objects.source import ObjectSource


def _write_box(path, extents=(0.04, 0.05, 0.06), offset=(0.0, 0.0, 0.0)):
    box = trimesh.creation.box(extents)
    box.apply_translation(offset)
    box.export(path)
    return box


def test_recentres_on_centre_of_mass_and_keeps_volume(tmp_path):
    _write_box(tmp_path / "b.stl", offset=(0.3, -0.2, 0.1))
    mesh = prepare_source(ObjectSource("b", "t", tmp_path / "b.stl"))
    assert np.allclose(mesh.vertices.mean(0), 0.0, atol=1e-9)
    assert mesh.volume_m3 == pytest.approx(0.04 * 0.05 * 0.06, rel=1e-6)
    assert mesh.watertight


def test_merges_duplicate_vertices_and_drops_degenerate_faces():
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    # Unmerged triangle soup (each face with its own vertices) plus a zero-area face.
    soup_v = box.vertices[box.faces].reshape(-1, 3)
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    soup_f = np.vstack([soup_f, [[0, 0, 1]]])
    mesh = prepare_mesh(trimesh.Trimesh(soup_v, soup_f, process=False), "soup")
    assert len(mesh.vertices) == 8
    assert len(mesh.faces) == 12
    assert mesh.watertight


def test_fixes_inverted_winding():
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    inverted = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    assert inverted.volume < 0
    mesh = prepare_mesh(inverted, "inverted")
    assert mesh.trimesh().volume == pytest.approx(0.05**3, rel=1e-6)


def test_scale_converts_millimetres(tmp_path):
    _write_box(tmp_path / "mm.obj", extents=(40.0, 50.0, 60.0))
    mesh = prepare_source(ObjectSource("mm", "t", tmp_path / "mm.obj", scale=0.001))
    assert np.allclose(np.sort(mesh.extents_m), [0.04, 0.05, 0.06], atol=1e-9)


@pytest.mark.parametrize(
    "content, problem",
    [
        (b"", "file is empty"),
        (b"solid x\nthis is not an stl at all\n\x00\x01garbage", "no triangles|cannot be read"),
    ],
)
def test_empty_and_corrupt_files_name_the_file(tmp_path, content, problem):
    path = tmp_path / "bad.stl"
    path.write_bytes(content)
    with pytest.raises(MeshError) as err:
        prepare_source(ObjectSource("bad", "t", path))
    assert str(path) in str(err.value)
    assert re.search(problem, str(err.value))


def test_non_mesh_file_names_the_file(tmp_path):
    path = tmp_path / "notes.obj"
    path.write_text("hello, this is a text file and not a mesh\n")
    with pytest.raises(MeshError) as err:
        prepare_source(ObjectSource("notes", "t", path))
    assert str(path) in str(err.value)
    assert "no triangles" in str(err.value) or "cannot be read" in str(err.value)


def test_nan_vertices_are_rejected(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    with pytest.raises(MeshError, match="NaN") as err:
        prepare_source(ObjectSource("nan", "t", path, scale=0.05))
    assert str(path) in str(err.value)


def test_zero_volume_mesh_is_rejected(tmp_path):
    # A flat 3 x 3 grid of points, 8 proper triangles, all in the plane z = 0.
    g = np.array([[x, y, 0.0] for y in (0, 0.02, 0.04) for x in (0, 0.02, 0.04)])
    quads = [(0, 1, 4, 3), (1, 2, 5, 4), (3, 4, 7, 6), (4, 5, 8, 7)]
    faces = [f for a, b, c, d in quads for f in ((a, b, c), (a, c, d))]
    path = tmp_path / "flat.obj"
    trimesh.Trimesh(g, faces, process=False).export(path)
    with pytest.raises(MeshError, match="zero volume") as err:
        prepare_source(ObjectSource("flat", "t", path))
    assert str(path) in str(err.value)


def test_wrong_units_are_caught():
    with pytest.raises(MeshError, match="wrong units"):
        prepare_mesh(trimesh.creation.box((40.0, 50.0, 60.0)), "in_mm")


def test_batch_skips_a_bad_mesh_with_a_warning(tmp_path, caplog):
    _write_box(tmp_path / "a_good.stl")
    (tmp_path / "b_empty.stl").write_bytes(b"")
    _write_box(tmp_path / "c_good.ply", extents=(0.03, 0.03, 0.03))
    sources = mesh_dir_sources(tmp_path)
    assert [s.name for s in sources] == ["a_good", "b_empty", "c_good"]
    with caplog.at_level(logging.WARNING):
        objects = load_objects(sources, cache_dir=tmp_path / "cache")
    assert [o.name for o in objects] == ["a_good", "c_good"]
    assert "b_empty.stl" in caplog.text and "empty" in caplog.text
    assert objects[0].mass_kg == pytest.approx(500.0 * 0.04 * 0.05 * 0.06, rel=1e-6)
