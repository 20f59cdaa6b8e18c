"""The scene recipe: what a task's ``[scene]`` table configures."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from hggd_sim.errors import ConfigError
from hggd_sim.objects.decompose import DecompositionParams
from hggd_sim.objects.library import ObjectPhysics
from hggd_sim.render.camera import CameraSpec
from hggd_sim.render.noise import DepthNoise
from hggd_sim.scene.physics import PhysicsOptions


@dataclass(frozen=True)
class SettleSpec:
    """When a scene counts as settled.

    Attributes:
        max_time_s: give up (and resample) after this much sim time.
        lin_vel_tol: every object slower than this (m/s) ...
        ang_vel_tol: ... and turning slower than this (rad/s) ...
        hold_s: ... for this long.
    """

    max_time_s: float = 4.0
    lin_vel_tol: float = 0.01
    ang_vel_tol: float = 0.2
    hold_s: float = 0.1


@dataclass(frozen=True)
class SceneRecipe:
    """How a task builds its scenes.

    Attributes:
        layout: ``pile`` (dropped into a temporary box, which is then removed) or
            ``packed`` (placed upright and close together).
        objects: object-set spec (see :mod:`hggd_sim.objects.sets`).
        num_objects: inclusive (min, max) object count.
        workspace_m: side of the square workspace on the table, centred on the origin.
        drop_height_m: pile: height of the lowest object above the table when released.
        packed_gap_m: packed: smallest gap between two objects' footprints.
        max_resamples: attempts at a valid scene before giving up.
    """

    layout: Literal["pile", "packed"] = "pile"
    objects: str = "ycb"
    num_objects: tuple[int, int] = (6, 8)
    workspace_m: float = 0.30
    drop_height_m: float = 0.05
    packed_gap_m: float = 0.01
    max_resamples: int = 10
    object_physics: ObjectPhysics = field(default_factory=ObjectPhysics)
    decomposition: DecompositionParams = field(default_factory=DecompositionParams)
    physics: PhysicsOptions = field(default_factory=PhysicsOptions)
    settle: SettleSpec = field(default_factory=SettleSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    depth_noise: DepthNoise = field(default_factory=DepthNoise)

    def validate(self) -> None:
        lo, hi = self.num_objects
        if not 1 <= lo <= hi <= 20:
            raise ConfigError("", "num_objects", f"need 1 <= min <= max <= 20, got {list(self.num_objects)}")
        if not 0.1 <= self.workspace_m <= 0.8:
            raise ConfigError("", "workspace_m", f"must be within 0.1..0.8 m, got {self.workspace_m}")
        if self.max_resamples < 1:
            raise ConfigError("", "max_resamples", "must be at least 1")
