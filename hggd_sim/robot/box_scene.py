"""A minimal robot scene for the robot layer's tests and benchmark: a table and boxes.

The table is a 0.6 x 0.6 m box geom ``table`` with its top face at ``TABLE_TOP_Z`` centred
on the origin; the robot stands at the given placement (by default beside the table, at
x = -0.62); each box is a free body ``object_{i:02d}`` with one box geom
``object_{i:02d}/hull_00``, resting on the table. Real scenes come from
:mod:`hggd_sim.scene`; this one only exists so the robot code can be tested on its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.grippers import default_gripper
from hggd_sim.robot.arm import RobotPlacement, attach_robot, set_home
from hggd_sim.scene import names
from hggd_sim.scene.physics import PhysicsOptions, apply_contact_options

TABLE_HALF_M = (0.3, 0.3, 0.02)


@dataclass(frozen=True)
class BoxSpec:
    """One box on the table.

    Attributes:
        half_size_m: (3,) half extents, metres.
        xy_m: (2,) centre on the table, world frame.
        yaw_rad: rotation about world z.
        mass_kg: mass.
        friction: sliding friction (the pads' own friction wins at pad contacts).
    """

    half_size_m: tuple[float, float, float] = (0.025, 0.025, 0.04)
    xy_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0
    mass_kg: float = 0.15
    friction: float = 1.0


def box_scene_spec(
    boxes: Sequence[BoxSpec],
    placement: RobotPlacement,
    physics: PhysicsOptions,
    gripper: GripperModel,
) -> mujoco.MjSpec:
    """The scene as a spec with ``gripper`` on the arm (see the module docstring)."""
    spec = mujoco.MjSpec()
    apply_contact_options(spec, physics)
    spec.worldbody.add_geom(
        name=names.TABLE_GEOM,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(TABLE_HALF_M),
        pos=[0.0, 0.0, names.TABLE_TOP_Z - TABLE_HALF_M[2]],
        friction=[1.0, 0.005, 0.0001],
    )
    attach_robot(spec, placement, gripper)
    for i, box in enumerate(boxes):
        half = 0.5 * box.yaw_rad
        body = spec.worldbody.add_body(
            name=names.object_body(i),
            pos=[*box.xy_m, names.TABLE_TOP_Z + box.half_size_m[2]],
            quat=[np.cos(half), 0.0, 0.0, np.sin(half)],
        )
        body.add_freejoint(name=names.object_joint(i))
        body.add_geom(
            name=names.object_geom(i, 0),
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(box.half_size_m),
            mass=box.mass_kg,
            friction=[box.friction, 0.005, 0.0001],
            solref=list(physics.object_solref),
        )
    return spec


def box_scene(
    boxes: Sequence[BoxSpec] = (BoxSpec(),),
    placement: RobotPlacement | None = None,
    physics: PhysicsOptions | None = None,
    settle_s: float = 0.2,
    gripper: GripperModel | None = None,
) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Compile the scene, put the robot at home and let the boxes settle for ``settle_s``.

    ``gripper`` is the one on the arm (None: the registry's default).
    """
    placement = placement or RobotPlacement()
    gripper = gripper if gripper is not None else default_gripper()
    model = box_scene_spec(boxes, placement, physics or PhysicsOptions(), gripper).compile()
    data = mujoco.MjData(model)
    set_home(model, data, placement, gripper)
    mujoco.mj_step(model, data, int(round(settle_s / model.opt.timestep)))
    return model, data
