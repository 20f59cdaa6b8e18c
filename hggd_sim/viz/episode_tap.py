"""Recording a live episode: the scene by name, its motion, and each attempt on both timelines.

    tap = EpisodeTap(path, scene, app_id, np.random.default_rng(record_seq), gripper)
    obs = observe(); tap.observed(k, obs)          # at detection time
    grasps = detector.detect(obs, rng)
    step = stepper.attempt(grasps, ...)
    tap.attempted(step.record, step.execution, grasps, detector, rate, removed=detection.removed)
    tap.close()

The tap is MuJoCo's control callback while it is open: every ``period_s`` of sim time it logs
the pose of every robot link and of every object still in the scene, and, while the gripper
is commanded closed, the finger-pad contacts with their normal forces. At detection
(:meth:`observed`) it logs the poses on both timelines, the observation and the cloud; after
the attempt (:meth:`attempted`) the detector's layers, its grasps and the grasps each
post-processing stage removed at the detection time, and
the outcome, the success rate and the object's rise at the time the outcome was decided
(detection plus the attempt's simulated seconds). An object that left the scene is cleared.
Nothing here runs in an episode that is not recorded.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import mujoco
import numpy as np

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.render.observation import Observation
from hggd_sim.render.pointcloud import depth_to_world_points
from hggd_sim.robot.handles import RobotHandles
from hggd_sim.viz import entities as ent
from hggd_sim.viz.contacts import pad_contacts
from hggd_sim.viz.detector_layers import detector_layers
from hggd_sim.viz.recording import EpisodeRecorder
from hggd_sim.viz.scene_layout import HasObjects, scene_layout

#: Body poses and pad contacts are recorded every this many seconds of sim time (25 Hz).
POSE_PERIOD_S = 0.04
#: Points of the cloud drawn in a recording (a random subset of the valid pixels).
RECORDED_POINTS = 20_000


class EpisodeTap:
    """Records one live episode into ``path`` (see the module docstring).

    Args:
        scene: the built scene (``model``, ``data``, ``objects``, ``active``).
        app_id: the rerun application id.
        rng: draws the recorded cloud subsets.
        gripper: the model of the gripper on the arm (the task's).
        period_s: sim seconds between two pose ticks.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        scene: HasObjects,
        app_id: str,
        rng: np.random.Generator,
        gripper: GripperModel,
        period_s: float = POSE_PERIOD_S,
        recording_id: str | None = None,
    ) -> None:
        self.scene, self.rng, self.period_s = scene, rng, float(period_s)
        self.recorder = EpisodeRecorder(path, app_id, recording_id)
        self.layout = scene_layout(scene)
        self.handles = RobotHandles.from_model(scene.model, gripper)
        self._scratch = mujoco.MjData(scene.model)
        self._paths = [ent.path_str(b.path) for b in self.layout.bodies]
        self._body_ids = self.layout.body_ids()
        bodies = self.layout.bodies
        self._object = np.array([-1 if b.object_index is None else b.object_index for b in bodies])
        n = len(scene.objects)
        self._shown_on_time = np.ones(n, dtype=bool)
        self._shown_on_attempt = np.ones(n, dtype=bool)
        self._had_contacts = False
        self._detection: tuple[int, float] | None = None
        self._obs: Observation | None = None
        self._rise: list[tuple[float, np.ndarray]] = []
        self._next_t = -np.inf
        self._log_scene()
        self.tick()
        mujoco.set_mjcb_control(self)

    def _log_scene(self) -> None:
        rec = self.recorder
        rec.log_static_meshes({tuple(ent.child(ent.SCENE, n)): m for n, m in self.layout.fixed.items()})
        rec.log_static_meshes({tuple(b.path): b.mesh for b in self.layout.bodies if b.object_index is None})
        for b in self.layout.bodies:
            if b.object_index is not None:
                rec.log_removable_mesh(b.path, b.mesh, b.properties)

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if data is self.scene.data and data.time >= self._next_t:
            self.tick()

    def tick(self) -> None:
        """Log the poses (and the pad contacts while the gripper is closed) now."""
        d = self.scene.data
        self._next_t = d.time + self.period_s
        self._clear_removed(self._shown_on_time, attempt=None, sim_time_s=d.time)
        self.recorder.log_body_poses(d.time, self._poses())
        if d.ctrl[self.handles.gripper_ctrl] > 0.0 or self._had_contacts:
            c = pad_contacts(self.scene.model, d, self.handles.pad_geom, self._scratch)
            if len(c.forces_n) or self._had_contacts:
                self.recorder.log_contacts(d.time, c.positions, c.normals, c.forces_n)
            self._had_contacts = len(c.forces_n) > 0
        if self._detection is not None:
            self._rise.append((d.time, d.xpos[self.handles.object_body, 2].copy()))

    def observed(self, attempt: int, obs: Observation) -> None:
        """At detection: the scene on both timelines, the camera, images and cloud."""
        d = self.scene.data
        t = float(d.time)
        self._clear_removed(self._shown_on_time, attempt=None, sim_time_s=t)
        self._clear_removed(self._shown_on_attempt, attempt=attempt, sim_time_s=None)
        self.recorder.log_body_poses(t, self._poses(), attempt=attempt)
        valid = obs.depth_m > 0
        points = depth_to_world_points(obs.depth_m, obs.K, obs.T_world_camera)
        keep = self.rng.permutation(len(points))[:RECORDED_POINTS]
        self.recorder.log_observation(attempt, obs, points[keep], obs.rgb[valid][keep], sim_time_s=t)
        self._detection, self._obs = (attempt, t), obs
        self._rise = [(t, d.xpos[self.handles.object_body, 2].copy())]

    def attempted(
        self,
        record,
        execution,
        grasps: Grasps,
        detector: object,
        rate: float | None,
        removed: Mapping[str, Grasps] | None = None,
    ) -> None:
        """After the attempt: layers and grasps at detection, outcome and rise when decided.

        Args:
            record: the attempt's :class:`~hggd_sim.protocol.records.AttemptRecord`.
            execution: its :class:`~hggd_sim.robot.measurement.AttemptMeasurement`
                (``sim_time_s``, ``grasp_index``, ``object_index``).
            detector: the detector that proposed ``grasps`` (its layers, if any, are logged).
            rate: the running grasp success rate, or None before any executed attempt.
            removed: per post-processing stage, the grasps it removed (world frame,
                :attr:`~hggd_sim.detectors.base.Detection.removed`); None logs none.
        """
        if self._detection is None or self._detection[0] != record.attempt:
            raise RuntimeError(f"attempt {record.attempt} was not observed by the recording first")
        attempt, t = self._detection
        t_decided = t + float(execution.sim_time_s)
        rec = self.recorder
        obs = self._obs
        rec.log_layers(attempt, detector_layers(detector, obs), obs, sim_time_s=t)
        chosen = execution.grasp_index if execution.grasp_index >= 0 else None
        rec.log_grasps(attempt, grasps, chosen, sim_time_s=t)
        if removed is not None:
            rec.log_removed_grasps(attempt, removed, sim_time_s=t)
        rec.log_outcome(attempt, record.outcome, record.object_name, record.detail, sim_time_s=t_decided)
        if rate is not None:
            rec.log_success_rate(attempt, rate, sim_time_s=t_decided)
        obj = execution.object_index
        if obj >= 0 and len(self._rise) > 1:
            times = np.array([s for s, _ in self._rise])
            z = np.array([zs[obj] for _, zs in self._rise])
            upto = times <= t_decided + 1e-9
            rec.log_rise(attempt, times[upto], z[upto] - z[0])
        self._detection, self._rise = None, []

    def close(self) -> None:
        """Stop the callback, log the final poses and finish the file."""
        if mujoco.get_mjcb_control() is self:
            mujoco.set_mjcb_control(None)
        self.tick()
        self.recorder.close()

    def _poses(self) -> dict[str, np.ndarray]:
        d = self.scene.data
        active = np.asarray(self.scene.active, dtype=bool)
        out = {}
        for path, b, i in zip(self._paths, self._body_ids, self._object, strict=True):
            if i < 0 or active[i]:
                T = np.eye(4)
                T[:3, :3], T[:3, 3] = d.xmat[b].reshape(3, 3), d.xpos[b]
                out[path] = T
        return out

    def _clear_removed(self, shown: np.ndarray, attempt: int | None, sim_time_s: float | None) -> None:
        gone = shown & ~np.asarray(self.scene.active, dtype=bool)
        for i in np.flatnonzero(gone):
            self.recorder.log_removed(self.layout.object_path(int(i)), attempt, sim_time_s)
        shown &= ~gone
