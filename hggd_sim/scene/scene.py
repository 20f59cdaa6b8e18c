"""A live scene: the compiled model and data, its objects, and what has been removed."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hggd_sim.objects.library import SimObject
from hggd_sim.robot.arm import RobotPlacement
from hggd_sim.scene import names
from hggd_sim.scene.parking import park_object
from hggd_sim.scene.recipe import SceneRecipe
from hggd_sim.transforms import pose_to_T


@dataclass
class Scene:
    """A built scene.

    Attributes:
        model, data: the MuJoCo model and its state.
        objects: the objects, index i is body ``object_{i:02d}``.
        recipe: the recipe it was built from.
        seed: the scene seed.
        robot: the robot placement (None for scenes without a robot).
        active: (n,) bool, False once an object is removed (grasped or knocked off).
        resamples: how many candidate scenes were rejected before this one.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    objects: list[SimObject]
    recipe: SceneRecipe
    seed: int
    robot: RobotPlacement | None
    active: np.ndarray
    resamples: int = 0

    def __post_init__(self) -> None:
        self.body_ids = np.array([self.model.body(names.object_body(i)).id for i in range(len(self.objects))])
        self._qpos_adr = np.array(
            [self.model.joint(names.object_joint(i)).qposadr[0] for i in range(len(self.objects))]
        )
        self._dof_adr = np.array(
            [self.model.joint(names.object_joint(i)).dofadr[0] for i in range(len(self.objects))]
        )
        self.geom_to_object = np.full(self.model.ngeom, -1, dtype=np.int32)
        for i, body in enumerate(self.body_ids):
            self.geom_to_object[self.model.geom_bodyid == body] = i

    @property
    def num_objects(self) -> int:
        return len(self.objects)

    def active_indices(self) -> list[int]:
        return [int(i) for i in np.flatnonzero(self.active)]

    def object_pose(self, i: int) -> np.ndarray:
        """T_world_object (4, 4) of object i (its centre-of-mass frame)."""
        adr = self._qpos_adr[i]
        return pose_to_T(self.data.qpos[adr : adr + 3], self.data.qpos[adr + 3 : adr + 7])

    def object_velocity(self, i: int) -> np.ndarray:
        """(6,) linear (world) and angular velocity of object i."""
        adr = self._dof_adr[i]
        return self.data.qvel[adr : adr + 6].copy()

    def object_hulls_world(self, i: int) -> list[np.ndarray]:
        """The convex hulls of object i in the world frame, each (V, 3)."""
        T = self.object_pose(i)
        return [h @ T[:3, :3].T + T[:3, 3] for h in self.objects[i].hulls]

    def remove_object(self, i: int) -> None:
        """Take object i out of the scene (see :mod:`hggd_sim.scene.parking`)."""
        park_object(
            self.model, self.data, i, int(self.body_ids[i]), int(self._qpos_adr[i]), int(self._dof_adr[i])
        )
        self.active[i] = False

    def remove_pile_box(self) -> None:
        m = self.model
        for key in ("px", "nx", "py", "ny"):
            g = m.geom(f"{names.PILE_BOX_PREFIX}{key}").id
            m.geom_contype[g] = 0
            m.geom_conaffinity[g] = 0
            m.geom_rgba[g, 3] = 0.0

    def in_workspace(self, i: int, margin_m: float = 0.05) -> bool:
        """Whether object i's centre is above the table and within the workspace (plus a margin)."""
        p = self.object_pose(i)[:3, 3]
        half = self.recipe.workspace_m / 2 + margin_m
        return bool(abs(p[0]) <= half and abs(p[1]) <= half and p[2] > names.TABLE_TOP_Z - 0.02)

    def to_json(self) -> dict:
        """The record written as ``scene.json``."""
        objects = []
        for i, obj in enumerate(self.objects):
            T = self.object_pose(i)
            adr = self._qpos_adr[i]
            objects.append(
                {
                    "index": i,
                    "name": obj.name,
                    "set": obj.set_name,
                    "mesh_hash": obj.mesh.content_hash,
                    "mass_kg": float(self.model.body_mass[self.body_ids[i]]),
                    "friction": obj.friction,
                    "active": bool(self.active[i]),
                    "position_m": T[:3, 3].tolist(),
                    "quat_wxyz": self.data.qpos[adr + 3 : adr + 7].tolist(),
                    "T_world_object": T.tolist(),
                }
            )
        return {
            "seed": self.seed,
            "layout": self.recipe.layout,
            "object_set": self.recipe.objects,
            "resamples": self.resamples,
            "sim_time_s": float(self.data.time),
            "objects": objects,
        }
