"""The observation camera of a scene: rendering plus the optional depth-noise model."""

from __future__ import annotations

import numpy as np

from hggd_sim.render.noise import DepthNoise
from hggd_sim.render.observation import Observation
from hggd_sim.render.renderer import RGBDRenderer
from hggd_sim.scene import names
from hggd_sim.scene.scene import Scene


class Observer:
    """Renders observations of one scene from its ``observation`` camera."""

    def __init__(self, scene: Scene, noise: DepthNoise | None = None) -> None:
        cam = scene.recipe.camera
        self.scene = scene
        self.noise = noise if noise is not None else scene.recipe.depth_noise
        self.renderer = RGBDRenderer(scene.model, names.CAMERA, cam.width, cam.height, scene.geom_to_object)

    def observe(self, rng: np.random.Generator | None = None, segmentation: bool = False) -> Observation:
        """One RGB-D observation of the current state. ``rng`` drives the depth noise."""
        obs = self.renderer.render(self.scene.data, segmentation=segmentation)
        if not self.noise.enabled:
            return obs
        if rng is None:
            raise ValueError("depth noise is enabled: pass an rng")
        depth = self.noise.apply(obs.depth_m, rng)
        return Observation(obs.rgb, depth, obs.K, obs.T_world_camera, obs.segmentation)

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> Observer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
