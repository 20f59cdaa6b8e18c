"""Object-level grasps: disk cache keyed by content and parameters, identical hits and misses."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hggd_sim.grasp.mesh_antipodal import AntipodalConfig
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.labels import object_grasps as og

SMALL = AntipodalConfig(n_surface_points=120, n_approach=4)


def test_cached_on_disk_and_identical_on_hit(box_object, tmp_path, monkeypatch):
    first = og.object_grasps(box_object, SMALL, 0, tmp_path, gripper=ROBOTIQ_2F85)
    files = sorted(tmp_path.glob("*.npz"))
    assert len(files) == 1 and files[0].name.startswith(box_object.mesh.content_hash[:16])
    assert len(first) > 20
    assert np.all(np.diff(first.score) <= 1e-6) and np.all((first.score >= 0) & (first.score <= 1))
    og.clear_object_grasp_cache()
    calls = []
    real = og.sample_object_grasps
    monkeypatch.setattr(og, "sample_object_grasps", lambda *a: calls.append(1) or real(*a))
    again = og.object_grasps(box_object, SMALL, 0, tmp_path, gripper=ROBOTIQ_2F85)
    assert calls == []  # read from disk, not resampled
    np.testing.assert_array_equal(again.T_world_grasp, first.T_world_grasp)
    np.testing.assert_array_equal(again.width_m, first.width_m)


def test_parameters_and_seed_are_part_of_the_key(box_object, tmp_path, monkeypatch):
    a = og.entry_name(box_object, SMALL, 0, ROBOTIQ_2F85)
    assert og.entry_name(box_object, SMALL, 1, ROBOTIQ_2F85) != a
    monkeypatch.setattr(og, "SAMPLER_VERSION", og.SAMPLER_VERSION + 1)
    assert og.entry_name(box_object, SMALL, 0, ROBOTIQ_2F85) != a  # a newer sampler never reads old entries
    monkeypatch.undo()
    other = replace(ROBOTIQ_2F85, digest="another-gripper")
    assert og.entry_name(box_object, SMALL, 0, other) != a  # nor does another gripper model
    assert (
        og.entry_name(box_object, AntipodalConfig(n_surface_points=121, n_approach=4), 0, ROBOTIQ_2F85) != a
    )
    og.object_grasps(box_object, SMALL, 0, tmp_path, gripper=ROBOTIQ_2F85)
    og.object_grasps(box_object, SMALL, 1, tmp_path, gripper=ROBOTIQ_2F85)
    assert len(list(tmp_path.glob("*.npz"))) == 2


def test_box_grasps_are_face_to_face(box_object, tmp_path):
    """On a 5 x 5 x 8 cm box the closing axis is along a box axis and the width fits it."""
    g = og.object_grasps(box_object, SMALL, 0, tmp_path, gripper=ROBOTIQ_2F85)
    y = np.abs(g.closing)
    assert np.all(y.max(axis=1) > np.cos(np.arctan(0.4)) - 1e-6)  # within the friction cone
    assert np.all(g.width_m <= 0.085 + 1e-9) and np.all(g.width_m >= 0.05)


def test_unreadable_entry_is_a_miss(box_object, tmp_path):
    (tmp_path / og.entry_name(box_object, SMALL, 0, ROBOTIQ_2F85)).write_bytes(b"not an npz")
    g = og.object_grasps(box_object, SMALL, 0, tmp_path, gripper=ROBOTIQ_2F85)
    assert len(g) > 0


def test_oracle_shim_is_the_same_function():
    from hggd_sim.detectors import oracle

    assert oracle.object_grasps is og.object_grasps
