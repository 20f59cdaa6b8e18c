"""Random camera viewpoints over the workspace, and moving the scene's camera to one.

Eyes lie on a spherical cap around the workspace: distance, elevation (above the table
plane) and azimuth (about world z, 0 = the default camera's side, +x, away from the robot
at -x) drawn uniformly within :class:`ViewSampler`'s ranges; each camera looks at a point
near the workspace centre (jittered within ``target_jitter_m`` in x and y).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hggd_sim.render.camera import look_at, mujoco_from_opencv_camera
from hggd_sim.scene import names
from hggd_sim.transforms import matrix_to_quat_wxyz


@dataclass(frozen=True)
class ViewSampler:
    """Ranges of the random viewpoints (metres, degrees).

    Attributes:
        distance_m: (min, max) eye distance from the look-at point.
        elevation_deg: (min, max) angle of the eye above the table plane.
        azimuth_deg: (min, max) about world z, 0 along +x.
        target_jitter_m: look-at point uniform in [-j, j]^2 around the centre, on the table.
        center: (3,) workspace centre.
    """

    distance_m: tuple[float, float] = (0.5, 0.8)
    elevation_deg: tuple[float, float] = (35.0, 75.0)
    azimuth_deg: tuple[float, float] = (-60.0, 60.0)
    target_jitter_m: float = 0.05
    center: tuple[float, float, float] = (0.0, 0.0, names.TABLE_TOP_Z)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """T_world_camera (4, 4), OpenCV axes, of one random view."""
        dist = rng.uniform(*self.distance_m)
        elev = np.radians(rng.uniform(*self.elevation_deg))
        azim = np.radians(rng.uniform(*self.azimuth_deg))
        target = np.asarray(self.center, dtype=np.float64).copy()
        target[:2] += rng.uniform(-self.target_jitter_m, self.target_jitter_m, 2)
        direction = [np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)]
        eye = target + dist * np.array(direction)
        return look_at(eye, target)


def set_camera_pose(model: mujoco.MjModel, data: mujoco.MjData, T_world_camera: np.ndarray) -> None:
    """Move the ``observation`` camera (a world-body camera) to ``T_world_camera`` (OpenCV axes)."""
    cam = model.camera(names.CAMERA).id
    T = mujoco_from_opencv_camera(np.asarray(T_world_camera, dtype=np.float64))
    model.cam_pos[cam] = T[:3, 3]
    model.cam_quat[cam] = matrix_to_quat_wxyz(T[:3, :3])
    mujoco.mj_forward(model, data)
