"""CoACD in a child process: a crash or hang costs one mesh, is named, and is remembered.

The stand-in workers (``tests/coacd_standins.py``) really crash, abort or hang in the child;
they reach it by import path, the ``worker`` argument or ``coacd_process.COACD_WORKER``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from hggd_sim import cli
from hggd_sim.errors import ConfigError
from hggd_sim.objects import coacd_process, decompose
from hggd_sim.objects.cache_build import build_cache
from hggd_sim.objects.coacd_process import CoacdUnavailable, DecompositionFailed
from hggd_sim.objects.decompose import DecompositionParams, lookup, remembered_failure
from hggd_sim.objects.library import load_object
from hggd_sim.objects.prepare import prepare_mesh, prepare_source
from hggd_sim.objects.source import ObjectSource

PARAMS = DecompositionParams()


def _box(name: str = "box", size: float = 0.04):
    return prepare_mesh(trimesh.creation.box((size, size, size)), name, name, "t")


def _forbid_children(monkeypatch) -> None:
    def forbidden(command, *args, **kwargs):
        raise AssertionError(f"a child process was started: {command[:2]}")

    monkeypatch.setattr(subprocess, "run", forbidden)


def _mesh_folder(folder: Path) -> dict[str, Path]:
    """good.stl (a 4 cm cube), wide.stl (a 6 cm cube, which segfault_if_wide crashes on) and
    an empty empty.stl (which fails preparation)."""
    folder.mkdir()
    paths = {name: folder / f"{name}.stl" for name in ("good", "wide", "empty")}
    trimesh.creation.box((0.04, 0.04, 0.04)).export(paths["good"])
    trimesh.creation.box((0.06, 0.06, 0.06)).export(paths["wide"])
    paths["empty"].write_bytes(b"")
    return paths


@pytest.mark.parametrize("worker, number", [("segfault", signal.SIGSEGV), ("abort", signal.SIGABRT)])
def test_a_native_crash_is_contained_named_and_remembered(tmp_path, monkeypatch, worker, number):
    mesh = _box("crashy_017")
    expected = rf"^crashy_017: .*signal {int(number)} \({number.name}\)"
    with pytest.raises(DecompositionFailed, match=expected) as info:
        decompose.decompose(mesh, PARAMS, tmp_path, worker=f"coacd_standins:{worker}")
    failure, marker = info.value.failure, info.value.marker
    assert failure.kind == "signal" and failure.signal == int(number)
    assert marker.parent == tmp_path and marker.name == f"{mesh.content_hash[:16]}-{PARAMS.key()}.failed.json"
    payload = json.loads(marker.read_text())
    assert (payload["mesh"], payload["signal"], payload["kind"]) == ("crashy_017", int(number), "signal")
    assert lookup(mesh, PARAMS, [tmp_path]) is None  # a marker is never taken for hulls
    assert [p.name for p in tmp_path.iterdir()] == [marker.name]

    _forbid_children(monkeypatch)  # a resumed run knows at once
    with pytest.raises(DecompositionFailed, match=f"remembered in {marker}") as again:
        decompose.decompose(mesh, PARAMS, tmp_path, worker=f"coacd_standins:{worker}")
    assert again.value.failure == failure


def test_other_parameters_or_another_coacd_try_again(tmp_path, monkeypatch):
    mesh = _box()
    with pytest.raises(DecompositionFailed):
        decompose.decompose(mesh, PARAMS, tmp_path, worker="coacd_standins:segfault")
    other = DecompositionParams(threshold=0.05)
    hulls = decompose.decompose(mesh, other, tmp_path, worker="coacd_standins:own_hull")
    np.testing.assert_allclose(hulls[0], mesh.vertices + [0.05, 0.0, 0.0], atol=1e-7)  # stored as float32
    assert remembered_failure(mesh, PARAMS, [tmp_path]) is not None  # the first parameters' still holds

    monkeypatch.setattr(coacd_process, "coacd_version", lambda: "99.0")
    hulls = decompose.decompose(mesh, PARAMS, tmp_path, worker="coacd_standins:own_hull")
    np.testing.assert_allclose(hulls[0], mesh.vertices + [PARAMS.threshold, 0.0, 0.0], atol=1e-7)
    assert remembered_failure(mesh, PARAMS, [tmp_path]) is None  # success removes the marker


def test_a_hang_is_stopped_at_the_timeout_and_a_longer_limit_tries_again(tmp_path, monkeypatch):
    mesh = _box("slow")
    start = time.perf_counter()
    with pytest.raises(DecompositionFailed, match="^slow: CoACD ran past the 1 s timeout") as info:
        decompose.decompose(mesh, PARAMS, tmp_path, timeout_s=1.0, worker="coacd_standins:hang")
    assert time.perf_counter() - start < 60  # the stand-in sleeps for an hour
    assert info.value.failure.kind == "timeout" and info.value.failure.timeout_s == 1.0
    with monkeypatch.context() as m:
        _forbid_children(m)
        with pytest.raises(DecompositionFailed, match="remembered"):
            decompose.decompose(mesh, PARAMS, tmp_path, timeout_s=1.0, worker="coacd_standins:hang")
    hulls = decompose.decompose(mesh, PARAMS, tmp_path, timeout_s=60.0, worker="coacd_standins:own_hull")
    assert len(hulls) == 1 and remembered_failure(mesh, PARAMS, [tmp_path]) is None


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in ("Z", "X")  # a zombie has ended; only its entry waits to be reaped


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads process states from /proc")
def test_the_child_ends_with_its_parent(tmp_path):
    """A run killed with SIGKILL must not leave its CoACD child running."""
    pid_file = tmp_path / "child.pid"
    script = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import numpy as np; "
        "from hggd_sim.objects.coacd_process import run_isolated; "
        f"run_isolated(np.zeros((4, 3)), np.zeros((1, 3), int), 'x', {{'pid_file': {str(pid_file)!r}}}, "
        "worker='coacd_standins:hang')"
    )
    parent = subprocess.Popen([sys.executable, "-c", script])
    try:
        deadline = time.monotonic() + 60
        while not pid_file.is_file() and time.monotonic() < deadline and parent.poll() is None:
            time.sleep(0.05)
        child = int(pid_file.read_text())
        assert _alive(child)
    finally:
        parent.kill()
        parent.wait()
    deadline = time.monotonic() + 10
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(child)


@pytest.mark.parametrize(
    "worker, text", [("raises", "RuntimeError: no cutting plane found"), ("no_parts", "no convex part")]
)
def test_an_error_in_coacd_is_remembered_with_its_text(tmp_path, worker, text):
    with pytest.raises(DecompositionFailed, match=text) as info:
        decompose.decompose(_box(), PARAMS, tmp_path, worker=f"coacd_standins:{worker}")
    assert info.value.failure.kind == "error" and info.value.failure.signal is None
    assert text in json.loads(info.value.marker.read_text())["reason"]


def test_a_child_that_cannot_run_is_not_blamed_on_the_mesh(tmp_path):
    mesh = _box()
    with pytest.raises(CoacdUnavailable, match="no_such_module"):
        decompose.decompose(mesh, PARAMS, tmp_path, worker="no_such_module:parts")
    assert list(tmp_path.iterdir()) == []  # nothing remembered
    with pytest.raises(ConfigError, match="timeout_s"):
        decompose.decompose(mesh, PARAMS, tmp_path, timeout_s=0.0)
    with pytest.raises(ConfigError, match="module:function"):
        decompose.decompose(mesh, PARAMS, tmp_path, worker="segfault")


def test_an_unreadable_or_foreign_marker_is_ignored(tmp_path, caplog):
    mesh = _box()
    with pytest.raises(DecompositionFailed) as info:
        decompose.decompose(mesh, PARAMS, tmp_path, worker="coacd_standins:segfault")
    marker = info.value.marker
    payload = json.loads(marker.read_text())
    for text in (
        json.dumps({**payload, "content_hash": "0" * 64}),
        json.dumps({**payload, "params": {**payload["params"], "seed": 1}}),
        json.dumps({**payload, "kind": "vanished"}),
        json.dumps({k: v for k, v in payload.items() if k != "reason"}),
        "{truncated",
    ):
        marker.write_text(text)
        assert remembered_failure(mesh, PARAMS, [tmp_path]) is None, text
    assert caplog.text.count("ignoring unreadable failure marker") == 3


def test_a_batch_with_a_crashing_mesh_finishes_names_it_and_remembers_it(tmp_path, monkeypatch, caplog):
    paths = _mesh_folder(tmp_path / "meshes")
    sources = [ObjectSource(name, "mesh-dir:t", path) for name, path in paths.items()]
    cache = tmp_path / "cache"
    kwargs = dict(workers=2, progress=False, worker="coacd_standins:segfault_if_wide")
    report = build_cache(sources, PARAMS, cache, **kwargs)
    assert report.built == ["good"] and report.cached == [] and list(report.failed) == ["empty", "wide"]
    assert "signal 11 (SIGSEGV)" in report.failed["wide"] and "empty" in report.failed["empty"]
    assert f"skipping {paths['wide']}: wide: CoACD crashed" in caplog.text
    assert lookup(prepare_source(sources[0]), PARAMS, [cache]) is not None

    _forbid_children(monkeypatch)
    again = build_cache(sources, PARAMS, cache, **kwargs)
    assert again.built == [] and again.cached == ["good"] and "remembered in" in again.failed["wide"]


def test_a_run_skips_a_mesh_that_crashes_coacd_and_its_resume_starts_no_child(tmp_path, monkeypatch, caplog):
    from hggd_sim.objects.library import ObjectPhysics
    from hggd_sim.scene.generate import ObjectPool

    paths = _mesh_folder(tmp_path / "meshes")
    monkeypatch.setattr(coacd_process, "COACD_WORKER", "coacd_standins:segfault_if_wide")
    sources = [ObjectSource(name, "mesh-dir:t", path) for name, path in paths.items()]
    pool = ObjectPool(sources, ObjectPhysics(), PARAMS)
    assert [pool.get(i) is not None for i in range(3)] == [True, False, False]
    assert f"skipping object {paths['wide']}: wide: CoACD crashed" in caplog.text
    assert "signal 11 (SIGSEGV)" in caplog.text

    _forbid_children(monkeypatch)
    resumed = ObjectPool(sources, ObjectPhysics(), PARAMS)
    assert [resumed.get(i) is not None for i in range(3)] == [True, False, False]


def test_the_committed_decompositions_are_used_without_a_child(tmp_path, monkeypatch):
    """The lookup a run makes (user cache, then the committed folder) starts no child on a hit;
    the committed folder stands in a temporary one, so the test holds whatever is committed."""
    paths = _mesh_folder(tmp_path / "meshes")
    source = ObjectSource("good", "mesh-dir:t", paths["good"])
    mesh = prepare_source(source)
    committed = tmp_path / "committed"
    decompose.store(mesh, PARAMS, [mesh.vertices], committed)
    monkeypatch.setattr(decompose, "BUNDLED_DECOMPOSITIONS", committed)
    _forbid_children(monkeypatch)
    obj = load_object(source)
    assert len(obj.hulls) == 1
    np.testing.assert_allclose(obj.hulls[0], mesh.vertices, atol=1e-7)


def test_assets_build_lists_what_it_skipped_and_why(tmp_path, monkeypatch, capsys):
    folder = tmp_path / "meshes"
    _mesh_folder(folder)
    monkeypatch.setattr(coacd_process, "COACD_WORKER", "coacd_standins:segfault_if_wide")
    argv = ["assets", "build", "--set", f"mesh-dir:{folder}", "--cache", str(tmp_path / "cache")]
    assert cli.main([*argv, "--workers", "2"]) == 0
    out = capsys.readouterr().out
    assert "1 decomposed, 0 already cached, 2 failed" in out
    assert "skipped empty: " in out and "file is empty" in out
    assert "skipped wide: wide: CoACD crashed: its child process died of signal 11 (SIGSEGV)" in out

    for flag, value in (("--workers", "0"), ("--timeout", "0"), ("--timeout", "-5")):
        with pytest.raises(SystemExit) as stop:
            cli.main([*argv, flag, value])
        err = capsys.readouterr().err
        assert stop.value.code == 2 and f"argument {flag}: must be" in err and f"'{value}'" in err
    with pytest.raises(ConfigError, match="workers"):
        build_cache([], PARAMS, tmp_path / "cache", workers=0, progress=False)
