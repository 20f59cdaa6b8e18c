"""``random``: the floor. Random grasps near observed surface points, no reasoning at all.

Each grasp: a cloud point drawn uniformly from the observed cloud (cropped to the workspace
above the table like every non-privileged detector's, see :mod:`hggd_sim.detectors.cloud`,
but not voxelised and without normals); an approach drawn uniformly from the directions
pointing down (the gripper comes from the upper hemisphere); a closing direction at a
uniform angle about it; a width uniform in [``min_width_m``, ``max_width_m``]; the centre
``U(0, max_depth_m)`` past the point along the approach; a uniform random score, so the
rank is random too.

It must not be cleverer than random: its policy (``policies/random.toml``) has no
post-processing stage (``pipeline = []``), and nothing prefers top-down approaches, the
table or quality. ``rng`` is its only source of randomness.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hggd_sim.detectors.base import StageTimer
from hggd_sim.detectors.cloud import CloudSettings, cropped_world_points
from hggd_sim.detectors.filters import ExecutionLimits
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.render.observation import Observation


@dataclass(frozen=True)
class RandomSettings:
    """Settings of the ``random`` detector (see the module docstring).

    Attributes:
        n_grasps: grasps drawn per call.
        min_width_m, max_width_m: the width range, metres (the default top is the 2F-85's
            stroke; :meth:`RandomDetector.bind_gripper` checks it fits the gripper's).
        max_depth_m: the centre lies up to this far past the surface point, metres.
        cloud: the crop, by default the workspace polygon itself (voxel and normal settings
            are unused).
        limits: only the workspace polygon and table height are used, for the crop.
    """

    n_grasps: int = 50
    min_width_m: float = 0.03
    max_width_m: float = 0.085
    max_depth_m: float = 0.02
    cloud: CloudSettings = field(default_factory=lambda: CloudSettings(crop_margin_m=0.0))
    limits: ExecutionLimits = field(default_factory=ExecutionLimits)

    def validate(self) -> None:
        if self.n_grasps < 1:
            raise ConfigError("", "n_grasps", "must be at least 1")
        if not 0.0 < self.min_width_m <= self.max_width_m:
            raise ConfigError("", "max_width_m", "need 0 < min_width_m <= max_width_m")
        if self.max_depth_m < 0.0:
            raise ConfigError("", "max_depth_m", "must be >= 0")


def random_downward_frames(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3, 3) rotations whose x (approach) is uniform over directions with z < 0 and
    whose y (closing) is at a uniform angle about it."""
    x = rng.normal(size=(n, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    x[:, 2] = -np.abs(x[:, 2])
    helper = np.where(np.abs(x[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(x, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(x, u)
    angle = rng.uniform(0.0, 2.0 * np.pi, (n, 1))
    y = np.cos(angle) * u + np.sin(angle) * v
    return np.stack([x, y, np.cross(x, y)], axis=-1)


class RandomDetector:
    """Uniformly random grasps at observed surface points (non-privileged)."""

    name = "random"
    privileged = False
    Settings = RandomSettings

    def __init__(self, settings: RandomSettings | None = None) -> None:
        self.settings = settings if settings is not None else RandomSettings()
        self.last_timings: dict[str, float] = {}

    def bind_gripper(self, gripper: GripperModel) -> None:
        """Check that the width range fits ``gripper``'s stroke (ConfigError otherwise)."""
        if self.settings.max_width_m > gripper.max_width_m:
            raise ConfigError(
                "",
                "max_width_m",
                f"{self.settings.max_width_m} exceeds gripper {gripper.name!r}'s stroke "
                f"{gripper.max_width_m}",
            )

    def detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        s, timer = self.settings, StageTimer()
        with timer.stage("cloud"):
            points = cropped_world_points(obs, s.cloud, s.limits)
        if len(points) == 0:
            self.last_timings = timer.timings
            return Grasps.empty()
        with timer.stage("sample"):
            n = s.n_grasps
            surface = points[rng.integers(0, len(points), n)]
            R = random_downward_frames(n, rng)
            T = np.zeros((n, 4, 4))
            T[:, :3, :3] = R
            T[:, :3, 3] = surface + rng.uniform(0.0, s.max_depth_m, (n, 1)) * R[:, :, 0]
            T[:, 3, 3] = 1.0
            width = rng.uniform(s.min_width_m, s.max_width_m, n)
            grasps = Grasps(T, width, rng.uniform(0.0, 1.0, n))
        self.last_timings = timer.timings
        return grasps.sorted()
