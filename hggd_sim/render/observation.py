"""The :class:`Observation` type: what a detector sees."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Observation:
    """One single-view RGB-D observation.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth_m: (H, W) float32, metres along the camera z axis, 0 where invalid.
        K: (3, 3) float64 pinhole intrinsics.
        T_world_camera: (4, 4) float64, OpenCV camera axes (x right, y down, z forward).
        segmentation: optional (H, W) int32 object index into the scene's objects, -1 for
            anything else. For label generation and privileged detectors only.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray
    segmentation: np.ndarray | None = None

    def __post_init__(self) -> None:
        h, w = self.depth_m.shape
        if self.rgb.shape != (h, w, 3) or self.rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be ({h}, {w}, 3) uint8, got {self.rgb.shape} {self.rgb.dtype}")
        if self.depth_m.dtype != np.float32:
            raise ValueError(f"depth_m must be float32, got {self.depth_m.dtype}")
        if self.K.shape != (3, 3) or self.T_world_camera.shape != (4, 4):
            raise ValueError("K must be (3, 3) and T_world_camera (4, 4)")
        if self.segmentation is not None and self.segmentation.shape != (h, w):
            raise ValueError(f"segmentation must be ({h}, {w}), got {self.segmentation.shape}")

    @property
    def height(self) -> int:
        return int(self.depth_m.shape[0])

    @property
    def width(self) -> int:
        return int(self.depth_m.shape[1])

    def without_privileged(self) -> Observation:
        """The same observation with the segmentation removed, as handed to a non-privileged detector."""
        return Observation(self.rgb, self.depth_m, self.K, self.T_world_camera, None)
