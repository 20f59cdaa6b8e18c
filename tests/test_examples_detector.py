"""examples/my_detector.py and its policy: the README's own-detector example loads, grasps a
box the way its docstring says, and runs an episode through the benchmark."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import SMALL_TASK

from hggd_sim.detectors.registry import load_policy, make_detector
from hggd_sim.protocol.run import RunRequest, run
from hggd_sim.render.observation import Observation
from hggd_sim.task import load_task

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "examples" / "my_detector.toml"


@pytest.fixture
def policy(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT))  # what PYTHONPATH=. does for the command line
    return load_policy(POLICY)


def _top_view(boxes: list[tuple[float, float, float, float, float]]) -> Observation:
    """A camera 1 m above the table looking straight down at flat-topped boxes
    (x0, x1, y0, y1, height), world metres; the table top is at z = 0."""
    h, w, f = 480, 640, 600.0
    K = np.array([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    T[2, 3] = 1.0
    depth = np.ones((h, w), np.float32)
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    for x0, x1, y0, y1, height in sorted(boxes, key=lambda b: b[4]):
        d = 1.0 - height
        x, y = (u - w / 2) / f * d, -(v - h / 2) / f * d
        depth[(x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)] = d
    return Observation(np.zeros((h, w, 3), np.uint8), depth, K, T)


def test_the_policy_names_the_example_class_and_its_settings(policy):
    assert policy.name == "my-detector"
    assert type(policy.settings).__name__ == "MySettings"
    assert policy.settings.cell_m == pytest.approx(0.04) and policy.settings.max_grasps == 20


def test_it_grasps_the_highest_box_top_down_across_its_narrow_side(policy):
    obs = _top_view([(-0.015, 0.015, -0.04, 0.04, 0.05), (0.10, 0.16, -0.03, 0.03, 0.03)])
    raw = make_detector(policy).detector.detect(obs, np.random.default_rng(0))
    assert len(raw) >= 2
    approach, closing = raw.T_world_grasp[:, :3, 0], raw.T_world_grasp[:, :3, 1]
    np.testing.assert_allclose(approach, np.tile([0.0, 0.0, -1.0], (len(raw), 1)), atol=1e-9)
    on_tall = raw.T_world_grasp[:, 0, 3] < 0.05
    assert on_tall[0], "the highest point ranks first"
    assert np.all(np.diff(raw.score) <= 0)
    centres = raw.T_world_grasp[on_tall, :3, 3]
    np.testing.assert_allclose(centres[:, 2], 0.05 - policy.settings.depth_m, atol=2e-3)
    assert np.all(np.abs(closing[on_tall, 0]) > 0.95), "closes across the 3 cm side, not the 8 cm one"
    np.testing.assert_allclose(raw.width_m[on_tall], 0.03 + 0.02, atol=6e-3)


def test_it_sees_nothing_on_an_empty_table(policy):
    raw = make_detector(policy).detector.detect(_top_view([]), np.random.default_rng(0))
    assert len(raw) == 0


def test_an_episode_with_it_lifts_an_object_with_straight_down_grasps(policy, tmp_path):
    task_path = tmp_path / "small.toml"
    task_path.write_text(SMALL_TASK)
    summary = run(RunRequest(load_task(task_path), policy, 1, 0, tmp_path / "run"), progress=False)
    rows = [json.loads(line) for line in (tmp_path / "run" / "attempts.jsonl").read_text().splitlines()]
    assert json.loads((tmp_path / "run" / "config.json").read_text())["policy"] == "my-detector"
    executed = [r for r in rows if r["grasp"] is not None]
    assert executed, "the detector found no grasp on the small packed scene"
    assert summary.attempts == len(executed)
    for r in executed:
        T = np.asarray(r["grasp"]["T_world_grasp"])
        assert T[2, 0] < -0.99, "every executed grasp approaches straight down"
    assert any(r["outcome"] == "success" for r in rows)
