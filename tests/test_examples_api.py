"""The public API: every name in hggd_sim.__all__ imports, `import hggd_sim` stays light, and
examples/api_script.py (docs/api.md's script) runs a scene, a detection and a run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ORACLE_FAST, SMALL_TASK

import hggd_sim

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", hggd_sim.__all__)
def test_every_public_name_imports(name):
    value = getattr(hggd_sim, name)
    assert value is not None
    if name != "__version__":
        module = hggd_sim._EXPORTS[name]
        assert getattr(sys.modules[module], name) is value


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'load_tasks'"):
        hggd_sim.load_tasks  # noqa: B018


def test_import_is_light():
    code = "import sys, hggd_sim; print(sorted(m for m in ('numpy', 'mujoco', 'torch') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_api_script_runs_a_scene_a_detection_and_a_run(tmp_path):
    task = tmp_path / "small.toml"
    task.write_text(SMALL_TASK)
    out = tmp_path / "run"
    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    script = ROOT / "examples" / "api_script.py"
    proc = subprocess.run(
        [sys.executable, str(script), str(task), ORACLE_FAST, str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    first, *table, last = proc.stdout.strip().splitlines()
    objects, grasps = first.split(",")[:2]
    assert 2 <= int(objects.split()[0]) <= 3 and int(grasps.split()[0]) > 0
    assert table[0] == "task small  policy oracle-fast  seed 0" and "  episodes            1" in table
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 1
    outcomes = [json.loads(line)["outcome"] for line in (out / "attempts.jsonl").read_text().splitlines()]
    assert last == "small/oracle-fast: " + ", ".join(outcomes) and outcomes
