"""Episode and scene recordings: written headless, verified by rerun, read back, strict."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from scipy.spatial.transform import Rotation

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.render.observation import Observation
from hggd_sim.transforms import make_T
from hggd_sim.viz.archetypes import CHOSEN_RGB, BodyMesh
from hggd_sim.viz.recording import EpisodeRecorder
from hggd_sim.viz.scene_recording import record_snapshot
from hggd_sim.viz.wireframe import SCORE_COLORMAP, grasp_wireframes

H, W = 12, 16
K = np.array([[20.0, 0.0, 7.5], [0.0, 21.0, 5.5], [0.0, 0.0, 1.0]])
T_WORLD_CAMERA = make_T(np.diag([1.0, -1.0, -1.0]), np.array([0.1, -0.2, 0.8]))
TETRA = BodyMesh(
    np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64) * 0.05,
    np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]),
    (0.8, 0.2, 0.2),
)
BODIES = ("object_00", "ur5e/base_link")  # a MuJoCo-style name holding "/" stays one entity


def observation() -> Observation:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 1.0, size=(H, W)).astype(np.float32)
    depth[0, 0] = 0.0
    return Observation(rgb, depth, K, T_WORLD_CAMERA)


def proposals() -> Grasps:
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, 0, 3] = np.arange(5) * 0.1
    return Grasps(T, np.linspace(0.02, 0.06, 5), np.array([0.3, 0.9, 0.1, 0.5, 0.7]))


def pose(i: int, t: float) -> np.ndarray:
    """Body i at time t: lifted by t metres and turned 10 t radians about z."""
    return make_T(Rotation.from_rotvec([0.0, 0.0, 10.0 * t]).as_matrix(), [0.1 * i, 0.0, t])


def read_rrd(path) -> dict[str, list[dict]]:
    """Entity path -> rows ({component column: value, timeline: int, "static": bool})."""
    rows: dict[str, list[dict]] = {}
    for chunk in RrdReader(path).store().stream():
        if chunk.entity_path.startswith("/__"):  # the recording's properties
            continue
        batch = chunk.to_record_batch()
        columns = {n: batch.column(n).to_pylist() for n in batch.schema.names if ":" in n}
        times = {
            t: batch.column(t).cast("int64").to_pylist() for t in chunk.timeline_names if t != "log_time"
        }
        for i in range(batch.num_rows):
            row = {n: v[i] for n, v in columns.items() if v[i] is not None}
            row.update({t: v[i] for t, v in times.items()})
            row["static"] = chunk.is_static
            rows.setdefault(chunk.entity_path, []).append(row)
    for entity_rows in rows.values():
        entity_rows.sort(key=lambda r: (r.get("attempt", -1), r.get("sim_time", -1)))
    return rows


def unpack_rgba(packed: int) -> tuple[int, int, int, int]:
    return tuple(int(packed) >> s & 0xFF for s in (24, 16, 8, 0))


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rrd")
    episode = folder / "recordings" / "episode_0000.rrd"
    obs = observation()
    with EpisodeRecorder(episode, "hggd_sim_test", recording_id="run-0") as rec:
        rec.log_static_meshes({name: TETRA for name in BODIES})
        rec.pose_flush_ticks = 2  # poses are sent in two batches
        for t in (0.0, 0.04, 0.08):
            rec.log_body_poses(t, {name: pose(i, t) for i, name in enumerate(BODIES)})
        points = np.random.default_rng(1).uniform(-0.1, 0.1, size=(30, 3))
        rec.log_observation(0, obs, points, np.full((30, 3), 200, dtype=np.uint8))
        rec.log_grasps(0, proposals(), 2, top_k=3)
        rec.log_outcome(0, Outcome.SUCCESS, "object_00", "lifted 15 cm")
        rec.log_success_rate(0, 1.0)
        rec.log_grasps(1, Grasps.empty(), None)
        rec.log_outcome(1, "no_grasp", None, sim_time_s=0.08)
        rec.log_success_rate(1, 1.0)
    snapshot = record_snapshot(
        folder / "scene.rrd",
        {"object_00": TETRA},
        {"object_00": pose(0, 0.1)},
        obs,
        np.zeros((4, 3)),
        grasps=proposals(),
    )
    return {"episode": episode, "snapshot": snapshot}


def test_recordings_pass_rerun_verify(recordings):
    paths = [str(p) for p in recordings.values()]
    result = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", *paths],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"{len(paths)} files verified without error" in result.stdout + result.stderr


def test_episode_entity_paths(recordings):
    rows = read_rrd(recordings["episode"])
    assert set(rows) == {
        "/world",
        "/world/scene/object_00",
        "/world/scene/ur5e\\/base_link",
        "/world/camera",
        "/world/camera/rgb",
        "/world/camera/depth",
        "/world/cloud",
        "/world/grasps/proposals",
        "/world/grasps/chosen",
        "/log/outcome",
        "/metrics/success_rate",
    }
    assert RrdReader(recordings["episode"]).recordings()[0].recording_id == "run-0"


def test_meshes_are_static_and_poses_follow_sim_time(recordings):
    rows = read_rrd(recordings["episode"])["/world/scene/ur5e\\/base_link"]
    mesh = [r for r in rows if "Mesh3D:vertex_positions" in r]
    assert len(mesh) == 1 and mesh[0]["static"]
    np.testing.assert_allclose(mesh[0]["Mesh3D:vertex_positions"], TETRA.vertices, atol=1e-7)
    assert mesh[0]["Mesh3D:triangle_indices"] == TETRA.faces.tolist()
    assert unpack_rgba(mesh[0]["Mesh3D:albedo_factor"][0]) == (204, 51, 51, 255)
    poses = [r for r in rows if "Transform3D:translation" in r]
    assert [r["sim_time"] for r in poses] == [0, 40_000_000, 80_000_000]  # nanoseconds
    assert all("attempt" not in r and not r["static"] for r in poses)
    np.testing.assert_allclose(
        [r["Transform3D:translation"][0] for r in poses],
        [[0.1, 0.0, 0.0], [0.1, 0.0, 0.04], [0.1, 0.0, 0.08]],
        atol=1e-7,
    )
    for r, t in zip(poses, (0.0, 0.04, 0.08), strict=True):
        R = Rotation.from_quat(r["Transform3D:quaternion"][0]).as_matrix()  # xyzw
        np.testing.assert_allclose(R, pose(1, t)[:3, :3], atol=1e-6)


def test_camera_is_logged_with_opencv_intrinsics(recordings):
    rows = read_rrd(recordings["episode"])
    cam = rows["/world/camera"][0]
    assert cam["attempt"] == 0 and "sim_time" not in cam
    # rerun stores 3x3 matrices column-major
    np.testing.assert_allclose(cam["Pinhole:image_from_camera"][0], K.T.ravel(), atol=1e-6)
    assert cam["Pinhole:resolution"][0] == [W, H]
    np.testing.assert_allclose(cam["Transform3D:translation"][0], [0.1, -0.2, 0.8], atol=1e-7)
    np.testing.assert_allclose(cam["Transform3D:mat3x3"][0], T_WORLD_CAMERA[:3, :3].T.ravel(), atol=1e-7)
    # RDF: right, down, forward (rerun's ViewCoordinates codes R=3, D=2, F=5)
    assert cam["Pinhole:camera_xyz"][0] == [3, 2, 5]
    depth = rows["/world/camera/depth"][0]
    assert depth["DepthImage:meter"] == [1.0]
    fmt = depth["DepthImage:format"][0]
    assert (fmt["width"], fmt["height"]) == (W, H)
    buffer = np.frombuffer(bytes(depth["DepthImage:buffer"][0]), dtype=np.float32)
    np.testing.assert_array_equal(buffer.reshape(H, W), observation().depth_m)
    rgb = rows["/world/camera/rgb"][0]
    np.testing.assert_array_equal(
        np.array(rgb["Image:buffer"][0], dtype=np.uint8).reshape(H, W, 3), observation().rgb
    )
    assert len(rows["/world/cloud"][0]["Points3D:positions"]) == 30


def test_grasps_top_k_by_score_and_the_chosen_one(recordings):
    rows = read_rrd(recordings["episode"])
    g = proposals()
    shown = [r for r in rows["/world/grasps/proposals"] if r["attempt"] == 0][0]
    strips = shown["LineStrips3D:strips"]
    assert len(strips) == 2 * 3  # top_k = 3 grasps, two strips each
    # the best three by score are grasps 1 (0.9), 4 (0.7), 3 (0.5), best first
    fingers, stem = grasp_wireframes(g.T_world_grasp[[1, 4, 3]], g.width_m[[1, 4, 3]])
    for j in range(3):
        np.testing.assert_allclose(strips[2 * j], fingers[j], atol=1e-7)
        np.testing.assert_allclose(strips[2 * j + 1], stem[j], atol=1e-7)
    colors = [unpack_rgba(c)[:3] for c in shown["LineStrips3D:colors"]]
    assert colors[0] == colors[1] == tuple(SCORE_COLORMAP[-1].astype(int))  # highest score
    assert colors[4] == colors[5] == tuple(SCORE_COLORMAP[0].astype(int))  # lowest shown
    chosen = [r for r in rows["/world/grasps/chosen"] if r["attempt"] == 0][0]
    fingers, _ = grasp_wireframes(g.T_world_grasp[[2]], g.width_m[[2]])
    np.testing.assert_allclose(chosen["LineStrips3D:strips"][0], fingers[0], atol=1e-7)
    assert unpack_rgba(chosen["LineStrips3D:colors"][0])[:3] == CHOSEN_RGB
    assert chosen["LineStrips3D:radii"][0] > shown["LineStrips3D:radii"][0]
    # attempt 1 had no grasps: both entities are cleared there
    for entity in ("/world/grasps/proposals", "/world/grasps/chosen"):
        later = [r for r in rows[entity] if r["attempt"] == 1]
        assert len(later) == 1 and "Clear:is_recursive" in later[0]


def test_outcomes_and_success_rate(recordings):
    rows = read_rrd(recordings["episode"])
    log = rows["/log/outcome"]
    assert [r["TextLog:text"][0] for r in log] == [
        "attempt 0: success [object_00]: lifted 15 cm",
        "attempt 1: no_grasp",
    ]
    assert [r["TextLog:level"][0] for r in log] == ["INFO", "WARN"]
    assert log[1]["sim_time"] == 80_000_000
    rate = rows["/metrics/success_rate"]
    assert [(r["attempt"], r["Scalars:scalars"][0]) for r in rate] == [(0, 1.0), (1, 1.0)]


def test_snapshot_is_all_static(recordings):
    rows = read_rrd(recordings["snapshot"])
    assert set(rows) == {
        "/world",
        "/world/scene/object_00",
        "/world/camera",
        "/world/camera/rgb",
        "/world/camera/depth",
        "/world/cloud",
        "/world/grasps/proposals",
    }
    assert all(r["static"] for entity in rows.values() for r in entity)
    body = rows["/world/scene/object_00"][0]
    np.testing.assert_allclose(body["Transform3D:translation"][0], [0.0, 0.0, 0.1], atol=1e-7)
    assert len(rows["/world/grasps/proposals"][0]["LineStrips3D:strips"]) == 2 * 5


def test_bad_calls_raise_in_strict_mode(tmp_path):
    path = tmp_path / "bad.rrd"
    with EpisodeRecorder(path) as rec:
        with pytest.raises(ValueError, match="channels"):
            rec.stream.log("world/bad", rr.Image(np.zeros((4, 4, 5), dtype=np.uint8)))
        with pytest.raises(ValueError, match="shape"):
            rec.log_observation(0, observation(), np.zeros((10, 2)))  # 2-D points
        with pytest.raises(ValueError, match="focal_length"):
            rr.Pinhole(focal_length=np.float64(20.0), width=W, height=H)
        with pytest.raises(IndexError, match="out of range"):
            rec.log_grasps(0, proposals(), 7)
        with pytest.raises(ValueError, match="in \\[0, 1\\]"):
            rec.log_success_rate(0, 1.5)
    # nothing was stored as a warning entity
    assert not any("bad" in e or "warn" in e.lower() for e in read_rrd(path))


def test_mesh_validation(tmp_path):
    with EpisodeRecorder(tmp_path / "m.rrd") as rec:
        with pytest.raises(ValueError, match="faces must be"):
            rec.log_static_meshes({"a": (TETRA.vertices, np.zeros((2, 4)), (1.0, 0.0, 0.0))})
        with pytest.raises(ValueError, match="vertex colours"):
            rec.log_static_meshes({"a": (TETRA.vertices, TETRA.faces, np.zeros((3, 3)))})
