"""Atomic writes keep the old file whole when a write fails, and leave no temporary files."""

from __future__ import annotations

import stat

import numpy as np
import pytest

from hggd_sim.atomic import atomic_savez, atomic_write_json, atomic_write_text


def test_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "summary.json"
    atomic_write_json(path, {"a": 1})

    def boom(*_):
        raise OSError("disk full")

    monkeypatch.setattr("hggd_sim.atomic.os.replace", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(path, "half")
    assert path.read_text() == '{\n  "a": 1\n}\n'
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_files_are_world_readable_and_npz_round_trips(tmp_path):
    path = atomic_savez(tmp_path / "sub" / "hulls.npz", hull_00=np.arange(12.0).reshape(4, 3))
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    with np.load(path) as data:
        assert np.array_equal(data["hull_00"], np.arange(12.0).reshape(4, 3))
