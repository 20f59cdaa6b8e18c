"""Camera intrinsics and pose, and the one conversion between MuJoCo and OpenCV camera axes.

MuJoCo cameras look along their -z axis with y up; the project uses OpenCV axes (x right,
y down, z forward). :func:`opencv_from_mujoco_camera` is the only place that converts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hggd_sim.errors import ConfigError
from hggd_sim.transforms import make_T

#: Rotation taking OpenCV camera axes to MuJoCo camera axes (and back: it is its own inverse).
R_MUJOCO_OPENCV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera looking from ``eye`` at ``target`` (world frame, metres).

    The defaults imitate a RealSense D435 colour stream at 640x360 (focal length about
    463 px), looking down at the workspace from the side opposite the robot.

    Attributes:
        eye: (3,) camera position.
        target: (3,) point on the optical axis.
        width, height: image size in pixels.
        focal_px: fx = fy in pixels.
    """

    eye: tuple[float, float, float] = (0.42, 0.0, 0.52)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    width: int = 640
    height: int = 360
    focal_px: float = 463.0

    def validate(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ConfigError("", "width", f"image must be at least 16x16, got {self.width}x{self.height}")
        if not self.focal_px > 0:
            raise ConfigError("", "focal_px", f"must be positive, got {self.focal_px}")
        if np.linalg.norm(np.subtract(self.eye, self.target)) < 1e-3:
            raise ConfigError("", "eye", "must differ from target")

    @property
    def K(self) -> np.ndarray:
        return intrinsics(self.width, self.height, self.focal_px)

    @property
    def fovy_deg(self) -> float:
        """MuJoCo's vertical field of view for this focal length."""
        return math.degrees(2.0 * math.atan(0.5 * self.height / self.focal_px))

    def T_world_camera(self) -> np.ndarray:
        return look_at(np.asarray(self.eye), np.asarray(self.target))


def intrinsics(width: int, height: int, focal_px: float) -> np.ndarray:
    """K (3, 3) of a square-pixel camera with the principal point at the image centre.

    Pixel (u, v) indexes the pixel whose centre is at (u, v), so the centre is at
    ((W - 1) / 2, (H - 1) / 2), which is where MuJoCo's optical axis meets the image.
    """
    return np.array(
        [[focal_px, 0.0, (width - 1) / 2.0], [0.0, focal_px, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
    )


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """T_world_camera (OpenCV axes) of a camera at ``eye`` whose z axis points at ``target``."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:  # looking (almost) straight down: image x along world -y
        x = np.array([0.0, -1.0, 0.0]) - z[1] * -z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_T(np.stack([x, y, z], axis=1), eye)


def opencv_from_mujoco_camera(T_world_mjcam: np.ndarray) -> np.ndarray:
    """Convert a MuJoCo camera pose (x right, y up, looking along -z) to OpenCV axes."""
    T = np.array(T_world_mjcam, dtype=np.float64, copy=True)
    T[:3, :3] = T[:3, :3] @ R_MUJOCO_OPENCV
    return T


def mujoco_from_opencv_camera(T_world_camera: np.ndarray) -> np.ndarray:
    """The inverse of :func:`opencv_from_mujoco_camera`."""
    return opencv_from_mujoco_camera(T_world_camera)
