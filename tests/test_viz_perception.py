"""One detection in a recording: the removed grasps per stage, the detector's spheres, strict."""

from __future__ import annotations

import numpy as np
import pytest
import rerun as rr
from test_viz_episode_tap import read_rows as read_rrd
from test_viz_recording import unpack_rgba

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.postprocess.pipeline import STAGES
from hggd_sim.viz.detector_layers import SpheresLayer
from hggd_sim.viz.perception import REMOVED_TOP_K, STAGE_PALETTE, stage_color
from hggd_sim.viz.recording import EpisodeRecorder
from hggd_sim.viz.wireframe import grasp_wireframes


def batch(n: int, x0: float = 0.0) -> Grasps:
    """n grasps along x from x0, scores rising with the index."""
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = x0 + 0.01 * np.arange(n)
    return Grasps(T, np.full(n, 0.04), np.linspace(0.1, 0.9, n))


@pytest.fixture(scope="module")
def removed_rows(tmp_path_factory):
    path = tmp_path_factory.mktemp("removed") / "episode.rrd"
    with EpisodeRecorder(path, "hggd_sim_test") as rec:
        rec.log_removed_grasps(0, {"nms": batch(3), "table_clearance": Grasps.empty()}, sim_time_s=1.5)
        rec.log_removed_grasps(
            1, {"nms": Grasps.empty(), "table_clearance": batch(REMOVED_TOP_K + 7, 0.5)}, sim_time_s=4.0
        )
    merged: dict[str, list[dict]] = {}
    for entity, rows in read_rrd(path).items():  # one row per time, whichever chunks hold it
        by_time: dict[tuple, dict] = {}
        for r in rows:
            by_time.setdefault((r.get("attempt"), r.get("sim_time")), {}).update(r)
        merged[entity] = list(by_time.values())
    return merged


def test_each_stage_is_its_own_entity_on_both_timelines(removed_rows):
    nms = removed_rows["/world/grasps/removed/nms"]
    table = removed_rows["/world/grasps/removed/table_clearance"]
    shown = [r for r in nms if r["attempt"] == 0]
    assert len(shown) == 1 and shown[0]["sim_time"] == 1_500_000_000  # nanoseconds
    row = shown[0]
    assert row["stage"] == ["nms"] and row["removed"] == [3]
    # best first: grasps 2, 1, 0, two strips each, drawn where they are
    g = batch(3)
    fingers, stem = grasp_wireframes(g.T_world_grasp[[2, 1, 0]], g.width_m[[2, 1, 0]])
    strips = row["LineStrips3D:strips"]
    assert len(strips) == 6
    np.testing.assert_allclose(strips[0], fingers[0], atol=1e-7)
    np.testing.assert_allclose(strips[5], stem[2], atol=1e-7)
    np.testing.assert_allclose(row["score"], np.repeat([0.9, 0.5, 0.1], 2), atol=1e-12)
    assert {unpack_rgba(c)[:3] for c in row["LineStrips3D:colors"]} == {tuple(stage_color("nms"))}
    # a stage that removed nothing is cleared at that attempt, so older grasps do not linger
    assert "Clear:is_recursive" in [r for r in table if r["attempt"] == 0][0]
    assert "Clear:is_recursive" in [r for r in nms if r["attempt"] == 1][0]
    later = [r for r in table if r["attempt"] == 1][0]
    assert later["sim_time"] == 4_000_000_000
    assert later["removed"] == [REMOVED_TOP_K + 7]  # all of them counted, the best drawn
    assert len(later["LineStrips3D:strips"]) == 2 * REMOVED_TOP_K
    assert min(later["score"]) > batch(REMOVED_TOP_K + 7).score[6]


def test_stage_colours_are_distinct_and_stable():
    colours = {tuple(stage_color(name)) for name in STAGES}
    assert len(colours) == len(STAGES) <= len(STAGE_PALETTE)
    assert tuple(stage_color("nms")) == tuple(STAGE_PALETTE[list(STAGES).index("nms")])
    assert tuple(stage_color("my_plugin_stage")) == tuple(stage_color("my_plugin_stage"))


def test_removed_grasps_must_be_grasps(tmp_path):
    with EpisodeRecorder(tmp_path / "bad.rrd") as rec:
        with pytest.raises(TypeError, match="stage 'nms' are a list"):
            rec.log_removed_grasps(0, {"nms": []})


def test_sphere_layer_is_accepted_in_strict_mode_as_a_wireframe(tmp_path):
    """The detector's regions (HGGD's NMG spheres) log through rerun's strict mode with the
    wireframe fill mode rerun knows; a fill mode it does not know raises."""
    path = tmp_path / "spheres.rrd"
    layer = SpheresLayer("nmg_regions", np.array([[0.1, 0.0, 0.2]]), np.array([0.03]), np.array([0.7]))
    with EpisodeRecorder(path) as rec:
        rec.log_layers(0, [layer], obs=None, sim_time_s=0.0)
        with pytest.raises(ValueError, match="wireframe"):
            rec.stream.log("world/bad", rr.Ellipsoids3D(half_sizes=[[1.0, 1.0, 1.0]], fill_mode="wireframe"))
    row = read_rrd(path)["/world/detector/nmg_regions"][0]
    assert row["Ellipsoids3D:fill_mode"] == [rr.components.FillMode.MajorWireframe.value]
    np.testing.assert_allclose(row["Ellipsoids3D:half_sizes"], [[0.03, 0.03, 0.03]], atol=1e-7)
    assert row["score"] == [0.7]
