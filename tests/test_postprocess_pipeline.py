"""The pipeline: built from a policy's TOML, run in order, what each stage removed."""

from __future__ import annotations

import numpy as np
import pytest

from hggd_sim.config import read_toml
from hggd_sim.detectors.registry import available_policies, load_policy, make_detector, policy_from_table
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.postprocess.pipeline import DEFAULT_STAGES, STAGES, pipeline_from_table
from hggd_sim.render.observation import Observation
from hggd_sim.scene.names import TABLE_TOP_Z
from hggd_sim.transforms import make_T

DOWN = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


def _obs() -> Observation:
    K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 180.0], [0.0, 0.0, 1.0]])
    T_WC = make_T(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, TABLE_TOP_Z + 1.0])
    depth = np.full((360, 640), 1.0, dtype=np.float32)
    depth[150:210, 290:350] = 0.95  # a 6 cm block 5 cm high under the camera
    return Observation(np.zeros((360, 640, 3), np.uint8), depth, K, T_WC)


def test_a_policy_without_a_pipeline_gets_the_default_one():
    p = pipeline_from_table({}, "x.toml")
    assert p.names == list(DEFAULT_STAGES) and p.cloud.voxel_m == 0.005
    assert pipeline_from_table({"pipeline": []}, "x.toml").names == []


@pytest.mark.parametrize(
    ("table", "field", "words"),
    [
        ({"pipeline": [{"stage": "nms"}, {"stage": "blur"}]}, "pipeline[1].stage", "valid stages: centring"),
        ({"pipeline": [{"max_grasps": 3}]}, "pipeline[0].stage", "missing"),
        ({"pipeline": [{"stage": "top_k", "max_grasps": 0}]}, "pipeline[0].max_grasps", "at least 1"),
        (
            {"pipeline": [{"stage": "nms"}, {"stage": "nms", "translation": 1}]},
            "pipeline[1].translation",
            "unknown",
        ),
        ({"pipeline": [{"stage": "nms"}, {"stage": "nms"}]}, "pipeline[1].stage", "twice"),
        ({"pipeline": {"stage": "nms"}}, "pipeline", "array of tables"),
        ({"pipeline_cloud": {"voxel_m": -1.0}}, "pipeline_cloud.voxel_m", "positive"),
    ],
)
def test_bad_pipelines_name_the_file_the_stage_index_and_the_field(table, field, words):
    with pytest.raises(ConfigError) as info:
        pipeline_from_table(table, "my-policy.toml")
    assert info.value.field == field and info.value.source == "my-policy.toml"
    assert words in str(info.value)
    if "valid stages" in words:
        assert all(name in str(info.value) for name in STAGES)


def test_every_shipped_policy_s_pipeline_loads_and_round_trips():
    for name in available_policies():
        policy = load_policy(name)
        table = policy.pipeline.to_table()
        again = pipeline_from_table(table, name)
        assert again.names == policy.pipeline.names and again.to_table() == table
    assert load_policy("random").pipeline.names == []
    tuned = load_policy("hggd-tuned").pipeline.names
    assert {"repair", "centring", "rank_moved_last", "finger_clearance", "occlusion_band"} <= set(tuned)
    assert not {"repair", "centring", "finger_clearance"} & set(load_policy("hggd").pipeline.names)


def test_the_pipeline_reports_what_each_stage_removed_in_the_world_frame():
    toml = {
        "pipeline": [
            {"stage": "execution_region", "max_approach_deg": 30.0},
            {"stage": "table_clearance"},
            {"stage": "nms"},
            {"stage": "top_k", "max_grasps": 1},
        ]
    }
    p = pipeline_from_table(toml, "x.toml")
    tilted = make_T(DOWN @ _ry(np.radians(50)), [0.0, 0.0, TABLE_TOP_Z + 0.1])
    T = np.stack(
        [
            make_T(DOWN, [0.0, 0.0, TABLE_TOP_Z + 0.10]),  # kept
            make_T(DOWN, [0.005, 0.0, TABLE_TOP_Z + 0.10]),  # a duplicate of the first: NMS
            tilted,  # off the cone: the execution region
            make_T(DOWN, [0.1, 0.1, TABLE_TOP_Z - 0.05]),  # too deep to lift: the table
            make_T(DOWN, [-0.1, 0.1, TABLE_TOP_Z + 0.10]),  # the second best: top_k
        ]
    )
    raw = Grasps(T, np.full(5, 0.04), np.array([0.9, 0.8, 0.95, 0.7, 0.6]))
    result = p.run(raw, _obs(), gripper=ROBOTIQ_2F85)
    assert len(result.grasps) == 1 and np.array_equal(result.grasps.T_world_grasp[0], T[0])
    removed = {k: v.T_world_grasp for k, v in result.removed.items()}
    assert set(removed) == {"execution_region", "table_clearance", "nms", "top_k"}
    assert np.array_equal(removed["execution_region"], T[2:3])
    assert np.array_equal(removed["table_clearance"], T[3:4])
    assert np.array_equal(removed["nms"], T[1:2]) and np.array_equal(removed["top_k"], T[4:5])
    assert set(result.stage_s) == set(removed)


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


PLUGIN = """
import numpy as np
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.transforms import make_T
from hggd_sim.scene.names import TABLE_TOP_Z

DOWN = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])

class Spray:
    name = "spray"
    privileged = False

    def detect(self, obs, rng):
        xy = rng.uniform(-0.6, 0.6, (200, 2))
        T = make_T(np.broadcast_to(DOWN, (200, 3, 3)), np.column_stack([xy, np.full(200, TABLE_TOP_Z + 0.1)]))
        return Grasps(T, np.full(200, 0.2), rng.uniform(0, 1, 200))
"""


def test_a_plug_in_detector_gets_the_default_pipeline(tmp_path, monkeypatch):
    (tmp_path / "spray_plugin.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    detector = make_detector(policy_from_table({"detector": "spray_plugin:Spray"}, "spray.toml"))
    assert detector.pipeline.names == list(DEFAULT_STAGES)
    grasps = detector.detect(_obs(), np.random.default_rng(0))
    # Raw: 200 grasps, widths of 20 cm, many outside the workspace; the default pipeline
    # keeps at most 50, inside the workspace, with widths clipped to the 2F-85's 85 mm.
    assert len(detector.last_raw) == 200 and len(grasps) <= 50
    assert (grasps.width_m <= 0.085).all() and np.all(np.diff(grasps.score) <= 0)
    assert len(detector.last_removed["execution_region"]) > 0
    total = sum(len(g) for g in detector.last_removed.values())
    assert total + len(grasps) == 200
    assert {f"post.{n}" for n in DEFAULT_STAGES} <= set(detector.last_timings)


def test_a_policy_file_names_its_stages_in_order(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('detector = "random"\n[[pipeline]]\nstage = "top_k"\nmax_grasps = 3\n')
    policy = load_policy(path)
    assert policy.pipeline.names == ["top_k"] and read_toml(path)["pipeline"][0]["max_grasps"] == 3
    grasps = make_detector(policy).detect(_obs(), np.random.default_rng(1))
    assert len(grasps) == 3
