"""Recording one clutter-clearing episode to a rerun ``.rrd`` file.

    meshes = visual_meshes(scene.model)                # hggd_sim.viz.mujoco_meshes
    with EpisodeRecorder(store.recording_path(i), "hggd_sim") as rec:
        rec.log_static_meshes(meshes)                  # once, body frames
        rec.log_body_poses(t, body_poses(scene.model, scene.data, meshes))  # ~25 Hz
        rec.log_observation(k, obs, points, colors)    # per attempt
        rec.log_grasps(k, grasps, chosen)
        rec.log_outcome(k, outcome, name, text)
        rec.log_success_rate(k, rate)

Entity paths and timelines are those of :mod:`hggd_sim.viz.entities`. The recording is
strict (rerun's strict mode is turned on for the process): a bad call raises. Each call sets
only its own timelines (``sim_time`` for poses, ``attempt`` for per-attempt data, plus
``sim_time`` where given). Body poses are buffered and sent in batches; ``close`` sends the
rest and finishes the file.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType

import numpy as np
import rerun as rr
from scipy.spatial.transform import Rotation

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.render.observation import Observation
from hggd_sim.viz import archetypes as arch
from hggd_sim.viz import entities as ent
from hggd_sim.viz.stream import close_recording, open_recording

_LEVELS = {Outcome.SUCCESS: "INFO", Outcome.SIM_ERROR: "ERROR"}

#: Body-pose ticks buffered before they are sent (2 s of sim time at 25 Hz).
POSE_FLUSH_TICKS = 50


class EpisodeRecorder:
    """A strict, headless rerun recording of one episode, streamed to ``path``."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        app_id: str = "hggd_sim",
        recording_id: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.pose_flush_ticks = POSE_FLUSH_TICKS
        self._pose_ticks: list[tuple[float, dict[str, np.ndarray]]] = []
        self._rec: rr.RecordingStream | None = open_recording(self.path, app_id, recording_id)

    @property
    def stream(self) -> rr.RecordingStream:
        """The underlying stream, for logging anything else."""
        if self._rec is None:
            raise RuntimeError(f"the recording {self.path} is closed")
        return self._rec

    def log_static_meshes(self, meshes: Mapping[str, arch.BodyMesh | tuple]) -> None:
        """Log each body's mesh once, static, in its body frame, at ``world/scene/<name>``.

        Args:
            meshes: name -> (vertices (V, 3) body frame metres, faces (F, 3), rgb colour).
        """
        for name in sorted(meshes):
            self.stream.log(ent.scene_body(name), arch.mesh3d(meshes[name]), static=True)

    def log_body_poses(self, sim_time_s: float, poses: Mapping[str, np.ndarray]) -> None:
        """Log T_world_body (4, 4) of each named body at ``sim_time_s`` (the caller decimates).

        Poses are buffered and sent as columns every ``pose_flush_ticks`` calls (and on
        :meth:`flush_poses` or :meth:`close`): one call per body per flush instead of one per
        body per tick, about 5x cheaper.
        """
        frame: dict[str, np.ndarray] = {}
        for name, T in poses.items():
            T = np.array(T, dtype=np.float64)
            if T.shape != (4, 4):
                raise ValueError(f"pose of {name!r} must be (4, 4), got {T.shape}")
            frame[name] = T
        self._pose_ticks.append((float(sim_time_s), frame))
        if len(self._pose_ticks) >= self.pose_flush_ticks:
            self.flush_poses()

    def flush_poses(self) -> None:
        """Send the buffered body poses to the recording."""
        names = sorted({name for _, frame in self._pose_ticks for name in frame})
        for name in names:
            ticks = [(t, frame[name]) for t, frame in self._pose_ticks if name in frame]
            T = np.stack([T for _, T in ticks])
            quat_xyzw = Rotation.from_matrix(T[:, :3, :3]).as_quat()  # rerun's order
            self.stream.send_columns(
                _scene_body_path(name),
                indexes=[rr.TimeColumn(ent.SIM_TIME, duration=[t for t, _ in ticks])],
                columns=rr.Transform3D.columns(translation=T[:, :3, 3], quaternion=quat_xyzw),
            )
        self._pose_ticks = []

    def log_observation(
        self,
        attempt: int,
        obs: Observation,
        points_world: np.ndarray,
        colors: np.ndarray | None = None,
        *,
        sim_time_s: float | None = None,
    ) -> None:
        """Log the camera pose and intrinsics, its RGB and depth images and the point cloud.

        Args:
            attempt: attempt index (the ``attempt`` timeline).
            obs: the observation the policy saw.
            points_world: (N, 3) back-projected points, world frame, metres.
            colors: optional (N, 3) point colours, uint8 or floats in [0, 1].
        """
        self._set_time(attempt=attempt, sim_time_s=sim_time_s)
        log_camera(self.stream, obs, points_world, colors)

    def log_grasps(
        self,
        attempt: int,
        grasps: Grasps,
        chosen_index: int | None,
        *,
        opening_m: float | None = None,
        top_k: int = 20,
        line_radius_m: float = 0.0015,
        sim_time_s: float | None = None,
    ) -> None:
        """Log the ``top_k`` best proposals coloured by score and the chosen grasp highlighted.

        Args:
            attempt: attempt index.
            grasps: the policy's proposals (any N, 0 included).
            chosen_index: index into ``grasps`` of the executed grasp, or None.
            opening_m: draw every gripper at this opening (e.g. the 2F-85's open 0.085 m)
                instead of each grasp's own width_m.
            top_k: number of proposals drawn.
            line_radius_m: line radius of the proposals; the chosen grasp is twice as thick.
        An empty batch or a None choice clears the entity, so an older attempt's grasps are
        not shown on this attempt.
        """
        self._set_time(attempt=attempt, sim_time_s=sim_time_s)
        proposals = arch.proposal_strips(grasps, top_k, line_radius_m, opening_m)
        if proposals is None:
            self.stream.log(ent.GRASP_PROPOSALS, rr.Clear(recursive=False))
        else:
            self.stream.log(ent.GRASP_PROPOSALS, proposals)
        if chosen_index is None:
            self.stream.log(ent.GRASP_CHOSEN, rr.Clear(recursive=False))
        else:
            chosen = arch.chosen_strips(grasps, chosen_index, line_radius_m, opening_m)
            self.stream.log(ent.GRASP_CHOSEN, chosen)

    def log_outcome(
        self,
        attempt: int,
        outcome: Outcome | str,
        object_name: str | None,
        text: str = "",
        *,
        sim_time_s: float | None = None,
    ) -> None:
        """Log one line ``attempt k: <outcome> [<object>]: <text>`` at ``log/outcome``.

        The level is INFO for a success, ERROR for a sim_error, WARN otherwise.
        """
        outcome = Outcome.parse(outcome)
        self._set_time(attempt=attempt, sim_time_s=sim_time_s)
        line = f"attempt {attempt}: {outcome.value}"
        if object_name is not None:
            line += f" [{object_name}]"
        if text:
            line += f": {text}"
        level = _LEVELS.get(outcome, "WARN")
        self.stream.log(ent.OUTCOME_LOG, rr.TextLog(line, level=level))

    def log_success_rate(self, attempt: int, rate: float) -> None:
        """Log the running grasp success rate (in [0, 1]) at ``metrics/success_rate``."""
        rate = float(rate)
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"a success rate must be in [0, 1], got {rate}")
        self._set_time(attempt=attempt)
        self.stream.log(ent.SUCCESS_RATE, rr.Scalars(rate))

    def close(self) -> None:
        """Flush everything to the file and close it; closing twice is harmless."""
        if self._rec is not None:
            self.flush_poses()
            close_recording(self._rec)
            self._rec = None

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _set_time(self, *, attempt: int | None = None, sim_time_s: float | None = None) -> None:
        rec = self.stream
        rec.reset_time()
        if attempt is not None:
            rec.set_time(ent.ATTEMPT, sequence=int(attempt))
        if sim_time_s is not None:
            rec.set_time(ent.SIM_TIME, duration=float(sim_time_s))


def _scene_body_path(name: str) -> str:
    """``world/scene/<name>`` as a string, the name escaped into one path part."""
    return f"{ent.SCENE}/{rr.escape_entity_path_part(name)}"


def log_camera(
    rec: rr.RecordingStream,
    obs: Observation,
    points_world: np.ndarray,
    colors: np.ndarray | None = None,
    *,
    static: bool = False,
) -> None:
    """Log the camera (T_world_camera + Pinhole), RGB, depth and the world-frame cloud."""
    rec.log(ent.CAMERA, arch.transform3d(obs.T_world_camera), arch.pinhole(obs), static=static)
    rec.log(ent.CAMERA_RGB, arch.rgb_image(obs), static=static)
    rec.log(ent.CAMERA_DEPTH, arch.depth_image(obs), static=static)
    rec.log(ent.CLOUD, arch.points3d(points_world, colors), static=static)
