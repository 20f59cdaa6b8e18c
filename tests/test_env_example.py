"""examples/gym_clear_pile.py runs one pile episode through Gymnasium and prints its rate."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("dm_env")

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "gym_clear_pile.py"


def test_gym_example_clears_a_pile_episode_and_prints_its_success_rate():
    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    out = subprocess.run([sys.executable, str(EXAMPLE)], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    m = re.search(r"(\d+) attempts, success rate (\d+)%, episode ended: (\w+)", out.stdout)
    assert m, out.stdout
    attempts, rate, end = int(m[1]), int(m[2]), m[3]
    assert 1 <= attempts <= 15 and 0 <= rate <= 100
    assert end in {"cleared", "emptied", "no_grasp", "max_attempts", "consecutive_failures", "sim_error"}
