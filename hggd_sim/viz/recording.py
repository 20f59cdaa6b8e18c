"""Recording one clutter-clearing episode to a rerun ``.rrd`` file.

    with EpisodeRecorder(store.recording_path(i), "hggd_sim") as rec:
        rec.log_static_meshes(meshes)                       # once, by entity path
        rec.log_body_poses(t, poses)                        # ~25 Hz, sim_time only
        rec.log_body_poses(t, poses, attempt=k)             # at detection, both timelines
        rec.log_observation(k, obs, points, colors, sim_time_s=t)
        rec.log_layers(k, layers, obs, sim_time_s=t)        # a detector's heat map, regions
        rec.log_grasps(k, grasps, chosen, sim_time_s=t)
        rec.log_removed_grasps(k, detection.removed, sim_time_s=t)  # per post-processing stage
        rec.log_outcome(k, outcome, name, text, sim_time_s=t_decided)
        rec.log_success_rate(k, rate, sim_time_s=t_decided)

Entity paths and timelines are those of :mod:`hggd_sim.viz.entities` (the episode glue,
:mod:`hggd_sim.viz.episode_tap`, names the bodies); what one detection logs (camera, layers,
grasps) is :mod:`hggd_sim.viz.perception`. The recording is strict (rerun's strict
mode is turned on for the process): a bad call raises. Each call sets only its own
timelines. Body poses are buffered and sent in batches; ``close`` sends the rest and
finishes the file.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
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
from hggd_sim.viz import perception
from hggd_sim.viz.detector_layers import HeatmapLayer, SpheresLayer
from hggd_sim.viz.stream import close_recording, open_recording

_LEVELS = {Outcome.SUCCESS: "INFO", Outcome.SIM_ERROR: "ERROR"}

#: Length of a contact arrow per newton of normal force (100 N: 5 cm).
CONTACT_M_PER_N = 0.0005

#: Body-pose ticks buffered before they are sent (20 s of sim time at 25 Hz).
POSE_FLUSH_TICKS = 500


class EpisodeRecorder:
    """A strict, headless rerun recording of one episode, streamed to ``path``."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        app_id: str = "hggd_sim",
        recording_id: str | None = None,
        optimize: bool = True,
    ) -> None:
        self.path = Path(path)
        #: Compact the file with ``rerun rrd optimize`` when it is closed.
        self.optimize = optimize
        self.pose_flush_ticks = POSE_FLUSH_TICKS
        self._pose_ticks: list[tuple[float, dict[str, np.ndarray]]] = []
        self._rec: rr.RecordingStream | None = open_recording(self.path, app_id, recording_id)

    @property
    def stream(self) -> rr.RecordingStream:
        """The underlying stream, for logging anything else."""
        if self._rec is None:
            raise RuntimeError(f"the recording {self.path} is closed")
        return self._rec

    def log_static_meshes(self, meshes: Mapping[str | tuple[str, ...], arch.BodyMesh | tuple]) -> None:
        """Log each mesh once, static, in its own frame.

        Args:
            meshes: entity path (a string, or a tuple of parts) or body name (a plain name
                becomes ``world/scene/<name>``) -> (vertices (V, 3) metres, faces (F, 3), rgb).
        """
        for key in sorted(meshes, key=str):
            self.stream.log(_entity(key), arch.mesh3d(meshes[key]), static=True)

    def log_body_poses(
        self, sim_time_s: float, poses: Mapping[str, np.ndarray], *, attempt: int | None = None
    ) -> None:
        """Log T_world_body (4, 4) of each entity at ``sim_time_s`` (the caller decimates).

        Args:
            poses: entity path string (escaped, see :func:`entities.path_str`) or body name
                (``world/scene/<name>``) -> T_world_body.
            attempt: also put these poses on the ``attempt`` timeline (sent at once).

        Poses on ``sim_time`` only are buffered and sent as columns every
        ``pose_flush_ticks`` calls (and on :meth:`flush_poses` or :meth:`close`): one call
        per body per flush instead of one per body per tick.
        """
        frame: dict[str, np.ndarray] = {}
        for name, T in poses.items():
            T = np.array(T, dtype=np.float64)
            if T.shape != (4, 4):
                raise ValueError(f"pose of {name!r} must be (4, 4), got {T.shape}")
            frame[name] = T
        if attempt is not None:
            for name, T in sorted(frame.items()):
                self._send_poses(name, [float(sim_time_s)], T[None], attempts=[int(attempt)])
            return
        self._pose_ticks.append((float(sim_time_s), frame))
        if len(self._pose_ticks) >= self.pose_flush_ticks:
            self.flush_poses()

    def flush_poses(self) -> None:
        """Send the buffered body poses to the recording."""
        names = sorted({name for _, frame in self._pose_ticks for name in frame})
        for name in names:
            ticks = [(t, frame[name]) for t, frame in self._pose_ticks if name in frame]
            self._send_poses(name, [t for t, _ in ticks], np.stack([T for _, T in ticks]))
        self._pose_ticks = []

    def _send_poses(
        self, name: str, times_s: list[float], T: np.ndarray, attempts: list[int] | None = None
    ) -> None:
        quat_xyzw = Rotation.from_matrix(T[:, :3, :3]).as_quat()  # rerun's order
        indexes = [rr.TimeColumn(ent.SIM_TIME, duration=times_s)]
        if attempts is not None:
            indexes.append(rr.TimeColumn(ent.ATTEMPT, sequence=attempts))
        self.stream.send_columns(
            _pose_path(name),
            indexes=indexes,
            columns=rr.Transform3D.columns(translation=T[:, :3, 3], quaternion=quat_xyzw),
        )

    def log_removable_mesh(
        self, path: list[str], mesh: arch.BodyMesh | tuple, properties: Mapping[str, str | float | int]
    ) -> None:
        """A mesh (body frame) with name -> value properties shown on hover, logged at the start
        of both timelines rather than static, so that :meth:`log_removed` can clear it."""
        self._set_time(attempt=0, sim_time_s=0.0)
        self.stream.log(path, arch.mesh3d(mesh), rr.AnyValues(**dict(properties)))

    def log_removed(self, path: list[str], attempt: int | None, sim_time_s: float | None) -> None:
        """Clear an entity (an object that left the scene) from ``attempt`` / ``sim_time_s`` on
        (each timeline given)."""
        self._set_time(attempt=attempt, sim_time_s=sim_time_s)
        self.stream.log(path, rr.Clear(recursive=True))

    def log_observation(
        self,
        attempt: int,
        obs: Observation,
        points_world: np.ndarray,
        colors: np.ndarray | None = None,
        *,
        sim_time_s: float | None = None,
    ) -> None:
        """The camera, images and (N, 3) world cloud (:func:`perception.log_camera`)."""
        self._set_time(attempt=attempt, sim_time_s=sim_time_s)
        perception.log_camera(self.stream, obs, points_world, colors)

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
        """The best proposals and the chosen grasp (:func:`perception.log_grasps`)."""
        self._set_time(attempt=attempt, sim_time_s=sim_time_s)
        perception.log_grasps(
            self.stream, grasps, chosen_index, opening_m=opening_m, top_k=top_k, line_radius_m=line_radius_m
        )

    def log_removed_grasps(
        self, attempt: int, removed: Mapping[str, Grasps], *, sim_time_s: float | None = None
    ) -> None:
        """The grasps each stage removed (:func:`perception.log_removed_grasps`)."""
        self._set_time(attempt=attempt, sim_time_s=sim_time_s)
        perception.log_removed_grasps(self.stream, removed)

    def log_layers(
        self,
        attempt: int,
        layers: Sequence[HeatmapLayer | SpheresLayer],
        obs: Observation,
        *,
        sim_time_s: float | None = None,
    ) -> None:
        """A detector's heat maps and spheres at ``attempt`` (:func:`perception.log_layers`)."""
        self._set_time(attempt=attempt, sim_time_s=sim_time_s)
        perception.log_layers(self.stream, layers, obs)

    def log_contacts(
        self,
        sim_time_s: float,
        positions: np.ndarray,
        normals: np.ndarray,
        forces_n: np.ndarray,
        m_per_n: float = CONTACT_M_PER_N,
    ) -> None:
        """Finger-pad contacts at ``world/contacts`` (arrows along the normals, length by force;
        cleared when there are none) and their summed normal force at ``metrics/pad_force_n``.

        Args:
            positions: (K, 3) world frame, metres; normals: (K, 3) unit; forces_n: (K,) newtons.
        """
        self._set_time(sim_time_s=sim_time_s)
        forces = np.asarray(forces_n, dtype=np.float64).reshape(-1)
        if len(forces) == 0:
            self.stream.log(ent.CONTACTS, rr.Clear(recursive=False))
        else:
            self.stream.log(ent.CONTACTS, arch.contact_arrows(positions, normals, forces, m_per_n))
        self.stream.log(ent.PAD_FORCE, rr.Scalars(float(forces.sum())))

    def log_rise(self, attempt: int, times_s: np.ndarray, rise_m: np.ndarray) -> None:
        """The rise (T,) metres of an attempt's object over sim times (T,) at ``metrics/rise_m``."""
        times = np.asarray(times_s, dtype=np.float64).reshape(-1)
        rise = np.asarray(rise_m, dtype=np.float64).reshape(-1)
        if len(times) != len(rise):
            raise ValueError(f"{len(times)} times but {len(rise)} rise values")
        if len(times) == 0:
            return
        self.stream.send_columns(
            ent.RISE,
            indexes=[rr.TimeColumn(ent.SIM_TIME, duration=times)],
            columns=rr.Scalars.columns(scalars=rise),
        )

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

    def log_success_rate(self, attempt: int, rate: float, *, sim_time_s: float | None = None) -> None:
        """Log the running grasp success rate (in [0, 1]) at ``metrics/success_rate``."""
        rate = float(rate)
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"a success rate must be in [0, 1], got {rate}")
        self._set_time(attempt=attempt, sim_time_s=sim_time_s)
        self.stream.log(ent.SUCCESS_RATE, rr.Scalars(rate))

    def close(self) -> None:
        """Flush everything to the file and close it; closing twice is harmless."""
        if self._rec is not None:
            self.flush_poses()
            close_recording(self._rec, self.path if self.optimize else None)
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


def _entity(key: str | tuple[str, ...] | list[str]) -> list[str]:
    """An entity path as parts: a tuple or list of parts, a path holding "world/", or a body
    name (``world/scene/<name>``)."""
    if isinstance(key, tuple | list):
        return list(key)
    return ent.scene_body(key)


def _pose_path(name: str) -> str:
    """An escaped entity path string: given as one, or ``world/scene/<name>`` for a body name."""
    if name.startswith(ent.WORLD + "/"):
        return name
    return ent.path_str(ent.scene_body(name))
