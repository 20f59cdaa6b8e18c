"""A recorded episode read back: named entities, one coherent time axis, physics layers."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ORACLE_FAST, SMALL_TASK
from rerun.chunk import RrdReader

from hggd_sim.detectors.registry import load_policy, make_detector
from hggd_sim.protocol.episode import EpisodeSetup, run_episode
from hggd_sim.scene.generate import ObjectPool
from hggd_sim.task import load_task

NS = 1e-9  # sim_time is stored in nanoseconds


def read_rows(path) -> dict[str, list[dict]]:
    """Entity path -> rows (component values, timeline values, "static")."""
    rows: dict[str, list[dict]] = {}
    for chunk in RrdReader(path).store().stream():
        batch = chunk.to_record_batch()
        skip = {*chunk.timeline_names, "rerun.controls.RowId"}
        columns = {n: batch.column(n).to_pylist() for n in batch.schema.names if n not in skip}
        times = {
            t: batch.column(t).cast("int64").to_pylist() for t in chunk.timeline_names if t != "log_time"
        }
        for i in range(batch.num_rows):
            row = {n: v[i] for n, v in columns.items() if v[i] is not None}
            row.update({t: v[i] for t, v in times.items() if v[i] is not None})
            row["static"] = chunk.is_static
            rows.setdefault(chunk.entity_path, []).append(row)
    return rows


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tap")
    (folder / "small.toml").write_text(SMALL_TASK)
    task = load_task(folder / "small.toml")
    policy = load_policy(ORACLE_FAST)
    setup = EpisodeSetup(task, policy.name, make_detector(policy), ObjectPool.from_recipe(task.scene))
    attempts = []
    path = folder / "episode_0000.rrd"
    run_episode(setup, 0, 5, attempts.append, recording=str(path))
    return read_rows(path), attempts


def test_objects_are_named_with_properties(episode):
    rows, attempts = episode
    objects = sorted(p for p in rows if p.startswith("/world/objects/"))
    assert objects and all("object_0" not in p for p in objects)
    for a in attempts:
        if a.object_name is not None:
            assert f"/world/objects/{a.object_name}" in objects
    props = [r for r in rows[objects[0]] if "mass_kg" in r]
    assert len(props) == 1
    value = props[0]
    assert value["name"] == [objects[0].rsplit("/", 1)[1]] and value["set"] == ["ycb-test"]
    assert value["mass_kg"][0] > 0 and value["body"][0].startswith("object_")
    assert "/world/scene/table" in rows and not any("park_shelf" in p for p in rows)
    assert any(p.startswith("/world/robot/ur5e") for p in rows)


def test_per_attempt_entities_share_the_detection_time_with_the_poses(episode):
    rows, attempts = episode
    link = rows["/world/robot/ur5e\\/wrist_3_link"]
    for a in attempts:
        k = a.attempt
        cam = [r for r in rows["/world/camera"] if r.get("attempt") == k]
        assert len(cam) == 1 and "sim_time" in cam[0]
        t = cam[0]["sim_time"]
        for entity in ("/world/camera/rgb", "/world/cloud", "/world/grasps/proposals"):
            assert [r["sim_time"] for r in rows[entity] if r.get("attempt") == k] == [t], entity
        shown = [r for r in rows["/world/grasps/proposals"] if r.get("attempt") == k][0]
        if "score" in shown:  # two strips per grasp, best first
            assert len(shown["score"]) == len(shown["LineStrips3D:strips"])
            assert shown["score"] == sorted(shown["score"], reverse=True)
        # the arm's pose at this attempt is on both timelines, at the same sim time
        pose = [r for r in link if r.get("attempt") == k and "Transform3D:translation" in r]
        assert len(pose) == 1 and pose[0]["sim_time"] == t
        outcome = [r for r in rows["/log/outcome"] if r.get("attempt") == k]
        assert len(outcome) == 1 and a.outcome.value in outcome[0]["TextLog:text"][0]
        if a.execution_s is not None:  # executed: decided after detection
            assert outcome[0]["sim_time"] > t
    # poses are also logged over sim time alone, at about 25 Hz
    timed = sorted(r["sim_time"] for r in link if "attempt" not in r and "Transform3D:translation" in r)
    assert len(timed) > 20
    assert np.median(np.diff(timed)) * NS == pytest.approx(0.04, abs=0.003)


def test_grasped_object_rises_contacts_push_and_it_is_cleared(episode):
    rows, attempts = episode
    wins = [a for a in attempts if a.outcome.value == "success"]
    if not wins:
        pytest.skip("the oracle grasped nothing in this episode")
    win = wins[0]
    rise = rows["/metrics/rise_m"]
    assert max(r["Scalars:scalars"][0] for r in rise) > 0.05  # the task's lift is counted from detection
    forces = [r["Arrows3D:vectors"] for r in rows["/world/contacts"] if "Arrows3D:vectors" in r]
    assert forces and max(len(f) for f in forces) >= 2  # both fingers touched
    assert max(r["Scalars:scalars"][0] for r in rows["/metrics/pad_force_n"]) > 5.0
    cleared = [r for r in rows[f"/world/objects/{win.object_name}"] if any("Clear" in k for k in r)]
    if win.attempt + 1 < len(attempts):  # gone from the next attempt's picture
        assert [r["attempt"] for r in cleared if "attempt" in r] == [win.attempt + 1]
    on_time = [r["sim_time"] for r in cleared if "sim_time" in r]
    outcome_t = [r["sim_time"] for r in rows["/log/outcome"] if r.get("attempt") == win.attempt][0]
    assert on_time and min(on_time) >= outcome_t


def test_each_post_processing_stage_has_its_removed_grasps_at_detection(episode):
    rows, attempts = episode
    stages = sorted(p.rsplit("/", 1)[1] for p in rows if p.startswith("/world/grasps/removed/"))
    assert "nms" in stages  # the oracle's default pipeline: nms always merges some
    assert set(stages) <= {
        "execution_region",
        "table_clearance",
        "cloud_collision",
        "open_gripper",
        "nms",
        "top_k",
    }
    drawn = 0
    for a in attempts:
        cam = [r for r in rows["/world/camera"] if r.get("attempt") == a.attempt][0]
        for stage in stages:
            at = [r for r in rows[f"/world/grasps/removed/{stage}"] if r.get("attempt") == a.attempt]
            assert at and {r["sim_time"] for r in at} == {cam["sim_time"]}, (stage, a.attempt)
            shown = [r for r in at if "LineStrips3D:strips" in r]
            if shown:  # else the stage removed nothing and its entity is cleared here
                drawn += 1
                props = [r for r in at if "stage" in r][0]
                assert (
                    props["stage"] == [stage]
                    and props["removed"][0] >= len(shown[0]["LineStrips3D:strips"]) // 2
                )
            else:
                assert any("Clear:is_recursive" in r for r in at)
    assert drawn > 0
