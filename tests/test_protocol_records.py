"""The on-disk attempt and episode rows."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from hggd_sim.errors import HggdSimError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.protocol.records import (
    AttemptRecord,
    ChosenGrasp,
    EndReason,
    EpisodeRecord,
    RecordError,
)

POSE = [[0.0, -1.0, 0.0, 0.1], [1.0, 0.0, 0.0, -0.2], [0.0, 0.0, 1.0, 0.05], [0.0, 0.0, 0.0, 1.0]]


def make_attempt(**overrides) -> AttemptRecord:
    values = dict(
        episode=3,
        episode_seed=123456789012345,
        attempt=1,
        grasp=ChosenGrasp(POSE, 0.042, 0.875),
        outcome=Outcome.SLIPPED,
        object_index=2,
        object_name="ycb_011_banana",
        knocked_off=("ycb_005_tomato_soup_can",),
        perception_s=0.125,
        planning_s=0.0625,
        execution_s=3.5,
    )
    values.update(overrides)
    return AttemptRecord(**values)


def make_episode(**overrides) -> EpisodeRecord:
    values = dict(
        episode=3,
        episode_seed=123456789012345,
        task="pile",
        policy="antipodal",
        num_objects=5,
        objects_removed=3,
        attempts=6,
        cleared=False,
        end_reason=EndReason.CONSECUTIVE_FAILURES,
        knocked_off=1,
        wall_s=41.25,
    )
    values.update(overrides)
    return EpisodeRecord(**values)


def test_attempt_json_has_the_documented_keys():
    data = json.loads(make_attempt().to_json())
    assert data == {
        "episode": 3,
        "episode_seed": 123456789012345,
        "attempt": 1,
        "grasp": {"T_world_grasp": POSE, "width_m": 0.042, "score": 0.875},
        "outcome": "slipped",
        "object_index": 2,
        "object_name": "ycb_011_banana",
        "knocked_off": ["ycb_005_tomato_soup_can"],
        "perception_s": 0.125,
        "planning_s": 0.0625,
        "execution_s": 3.5,
        "detail": "",
    }
    assert "\n" not in make_attempt().to_json()
    # Rows written before the detail field existed still read.
    del data["detail"]
    assert AttemptRecord.from_dict(data).detail == ""


def test_attempt_round_trip_is_exact():
    rng = np.random.default_rng(0)
    T = np.eye(4)
    T[:3, 3] = rng.normal(size=3)
    rec = make_attempt(grasp=ChosenGrasp(T, float(rng.random()) * 0.08, float(rng.random())))
    back = AttemptRecord.from_json(rec.to_json())
    assert back == rec
    np.testing.assert_array_equal(back.grasp.T, T)


def test_no_grasp_row_round_trips_with_nulls():
    rec = make_attempt(
        grasp=None,
        outcome="no_grasp",
        object_index=None,
        object_name=None,
        knocked_off=[],
        planning_s=None,
        execution_s=None,
    )
    assert rec.outcome is Outcome.NO_GRASP  # a string is coerced to the enum
    data = json.loads(rec.to_json())
    assert data["grasp"] is None and data["object_name"] is None and data["knocked_off"] == []
    assert AttemptRecord.from_json(rec.to_json()) == rec


def test_chosen_grasp_from_batch():
    T = np.tile(np.eye(4), (3, 1, 1))
    T[1, :3, 3] = [0.1, 0.2, 0.3]
    g = Grasps(T, np.array([0.01, 0.02, 0.03]), np.array([0.9, 0.8, 0.7]))
    c = ChosenGrasp.from_grasps(g, 1)
    assert (c.width_m, c.score) == (0.02, 0.8)
    np.testing.assert_array_equal(c.T, T[1])


@pytest.mark.parametrize(
    "overrides, match",
    [
        (dict(outcome="no_grasp"), "no_grasp"),
        (dict(grasp=None), "needs its grasp"),
        (dict(object_name=None), "object_index and object_name"),
        (dict(episode=-1), "episode"),
        (dict(attempt=True), "attempt"),
        (dict(perception_s=float("nan")), "finite"),
        (dict(execution_s=-1.0), ">= 0"),
        (dict(knocked_off="ycb_011_banana"), "list of names"),
        (dict(outcome="dropped"), "valid outcomes"),
    ],
)
def test_attempt_validation(overrides, match):
    with pytest.raises(RecordError, match=match):
        make_attempt(**overrides)


def test_sim_error_may_have_no_grasp():
    rec = make_attempt(grasp=None, outcome="sim_error", planning_s=None, execution_s=None)
    assert AttemptRecord.from_json(rec.to_json()) == rec


def test_episode_round_trip_and_keys():
    rec = make_episode()
    data = json.loads(rec.to_json())
    assert data["end_reason"] == "consecutive_failures" and data["cleared"] is False
    assert set(data) == {
        "episode",
        "episode_seed",
        "task",
        "policy",
        "num_objects",
        "objects_removed",
        "attempts",
        "cleared",
        "end_reason",
        "knocked_off",
        "wall_s",
    }
    assert EpisodeRecord.from_json(rec.to_json()) == rec


def test_numpy_scalars_are_stored_as_plain_json():
    rec = make_episode(num_objects=np.int64(5), cleared=np.bool_(False), episode=np.int32(3))
    assert json.loads(rec.to_json())["num_objects"] == 5
    assert EpisodeRecord.from_json(rec.to_json()) == rec


@pytest.mark.parametrize(
    "overrides, match",
    [
        (dict(cleared=True), "cleared"),
        (dict(end_reason="cleared"), "cleared"),
        (dict(end_reason="timeout"), "valid: cleared, emptied, no_grasp"),
        (dict(objects_removed=5), "exceeds num_objects"),
        (dict(cleared=1), "bool"),
    ],
)
def test_episode_validation(overrides, match):
    with pytest.raises(RecordError, match=match):
        make_episode(**overrides)


def test_from_json_names_missing_and_unknown_fields():
    data = make_episode().to_dict()
    del data["wall_s"]
    data["colour"] = "red"
    with pytest.raises(RecordError, match=r"missing fields \['wall_s'\], unknown fields \['colour'\]"):
        EpisodeRecord.from_json(json.dumps(data))
    with pytest.raises(RecordError, match="not valid JSON"):
        EpisodeRecord.from_json('{"episode": 3, "episo')
    assert issubclass(RecordError, HggdSimError)


def test_protocol_imports_without_rerun():
    code = (
        "import sys, hggd_sim.protocol.store, hggd_sim.protocol.metrics; "
        "assert 'rerun' not in sys.modules, 'rerun imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_wrongly_typed_json_fields_raise_record_errors():
    data = make_attempt().to_dict()
    data["knocked_off"] = None
    with pytest.raises(RecordError, match="attempt"):
        AttemptRecord.from_json(json.dumps(data))
    data = make_attempt().to_dict()
    data["grasp"]["T_world_grasp"] = [[1, 0], [0, 1]]
    with pytest.raises(RecordError, match="4x4"):
        AttemptRecord.from_json(json.dumps(data))
