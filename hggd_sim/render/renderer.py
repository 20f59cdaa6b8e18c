"""Off-screen RGB-D rendering of the observation camera, in one render pass.

Shadows, reflections and MSAA are off (they cost about 10x on a software renderer). Colour
and depth are read from the same frame; segmentation, when asked for, costs a second pass.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from hggd_sim.render.camera import intrinsics, opencv_from_mujoco_camera
from hggd_sim.render.observation import Observation
from hggd_sim.transforms import make_T


class RGBDRenderer:
    """Renders :class:`Observation` objects from one named camera of a model.

    Args:
        model: the compiled scene; its offscreen buffer must hold width x height.
        camera: name of the camera.
        width, height: image size in pixels.
        geom_to_object: (ngeom,) int32 object index of each geom, -1 for the rest; needed
            for segmentation.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: str,
        width: int,
        height: int,
        geom_to_object: np.ndarray | None = None,
    ) -> None:
        self.model = model
        self.camera_id = model.camera(camera).id
        self.width, self.height = width, height
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)
        self._zbuf = np.empty((height, width), dtype=np.float32)
        self._geom_to_object = geom_to_object
        fovy = math.radians(float(model.cam_fovy[self.camera_id]))
        self.K = intrinsics(width, height, 0.5 * height / math.tan(0.5 * fovy))
        extent = float(model.stat.extent)
        self._near = float(model.vis.map.znear) * extent
        self._far = float(model.vis.map.zfar) * extent

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> RGBDRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def camera_pose(self, data: mujoco.MjData) -> np.ndarray:
        """T_world_camera (4, 4), OpenCV axes."""
        R = data.cam_xmat[self.camera_id].reshape(3, 3)
        return opencv_from_mujoco_camera(make_T(R, data.cam_xpos[self.camera_id]))

    def _linear_depth(self, zbuf: np.ndarray) -> np.ndarray:
        """MuJoCo's reversed z-buffer (1 = near, 0 = far) to metres; the far plane reads 0."""
        near, far = self._near, self._far
        c = -0.5 * (-(far + near) / (far - near)) - 0.5
        d = -0.5 * (-(2.0 * far * near) / (far - near))
        z = zbuf.astype(np.float64)
        depth = d / (z + c)
        depth[(z <= 1e-7) | (depth >= 0.999 * far)] = 0.0
        return depth.astype(np.float32)

    def render(self, data: mujoco.MjData, segmentation: bool = False) -> Observation:
        """Render colour and depth (and optionally segmentation) of the current state."""
        r = self._renderer
        r.update_scene(data, camera=self.camera_id)
        ctx = r._mjr_context
        if r._gl_context:
            r._gl_context.make_current()
        mujoco.mjr_render(r._rect, r.scene, ctx)
        mujoco.mjr_readPixels(self._rgb, self._zbuf, r._rect, ctx)
        rgb = np.ascontiguousarray(self._rgb[::-1])
        depth = self._linear_depth(self._zbuf[::-1])
        seg = self._segmentation(data) if segmentation else None
        return Observation(rgb, depth, self.K.copy(), self.camera_pose(data), seg)

    def _segmentation(self, data: mujoco.MjData) -> np.ndarray:
        if self._geom_to_object is None:
            raise ValueError("segmentation needs geom_to_object")
        r = self._renderer
        r.enable_segmentation_rendering()
        try:
            r.update_scene(data, camera=self.camera_id)
            ids = r.render()
        finally:
            r.disable_segmentation_rendering()
        geom_id, obj_type = ids[..., 0], ids[..., 1]
        seg = np.full(geom_id.shape, -1, dtype=np.int32)
        is_geom = (obj_type == int(mujoco.mjtObj.mjOBJ_GEOM)) & (geom_id >= 0)
        seg[is_geom] = self._geom_to_object[geom_id[is_geom]]
        return seg
