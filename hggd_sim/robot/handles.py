"""Ids of the robot and scene elements in a compiled scene model, looked up once.

The robot is found through the names of :mod:`hggd_sim.robot.arm` and of the gripper
model's MJCF (:class:`hggd_sim.grasp.gripper.GripperMjcf`), the objects and the
table through :mod:`hggd_sim.scene.names`. Everything here is an array a per-step check can
index without a Python loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.robot.arm import ARM_ACTUATORS, ARM_JOINTS, GRIPPER_PREFIX, PREFIX, gripper_name, pinch_site
from hggd_sim.scene import names


@dataclass(frozen=True)
class RobotHandles:
    """Resolved ids of one scene model.

    Attributes:
        arm_qpos, arm_dof, arm_ctrl: (6,) qpos addresses, dof addresses, actuator ids.
        gripper: the model of the gripper on the arm (its open and closed commands).
        gripper_ctrl: actuator id of the gripper (``gripper.mjcf.actuator``).
        finger_qpos, finger_dof: qpos and dof addresses of the gripper's joints.
        driver_dof: dof address of ``gripper.mjcf.driver_joint`` (it stops when the fingers do).
        pinch_site: site id of the pinch site.
        robot_geom: (ngeom,) bool, geoms on a robot body.
        pad_geom: (ngeom,) bool, the finger-pad geoms (``gripper.mjcf.pad_geoms``).
        finger_side: (ngeom,) int8, 1 on the left distal finger, 2 on the right, 0 elsewhere.
        geom_object: (ngeom,) int, object index of each geom, -1 for non-objects.
        table_geom: id of the ``table`` geom, or -1.
        table_top_z: world height of the table top (``TABLE_TOP_Z`` if there is no table).
        object_body: (n_objects,) body ids of ``object_00``, ``object_01``, ...
        object_qpos, object_dof: (n_objects,) free-joint qpos and dof addresses.
    """

    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    arm_ctrl: np.ndarray
    gripper: GripperModel
    gripper_ctrl: int
    finger_qpos: np.ndarray
    finger_dof: np.ndarray
    driver_dof: int
    pinch_site: int
    robot_geom: np.ndarray
    pad_geom: np.ndarray
    finger_side: np.ndarray
    geom_object: np.ndarray
    table_geom: int
    table_top_z: float
    object_body: np.ndarray
    object_qpos: np.ndarray
    object_dof: np.ndarray

    @staticmethod
    def from_model(model: mujoco.MjModel, gripper: GripperModel) -> RobotHandles:
        """Look the ids up in ``model``; ``gripper``'s open and closed commands must lie in the
        gripper actuator's control range (a ValueError names both otherwise)."""
        mjcf = gripper.mjcf
        actuator = model.actuator(gripper_name(mjcf.actuator))
        lo, hi = (float(v) for v in actuator.ctrlrange)
        if not all(lo <= c <= hi for c in (gripper.ctrl_open, gripper.ctrl_closed)):
            raise ValueError(
                f"gripper model {gripper.name!r}: ctrl_open {gripper.ctrl_open} and ctrl_closed "
                f"{gripper.ctrl_closed} must lie in {actuator.name}'s ctrlrange [{lo}, {hi}]"
            )
        arm_joints = [model.joint(n) for n in ARM_JOINTS]
        body_names = [model.body(b).name for b in range(model.nbody)]
        robot_body = np.array([n.startswith(PREFIX) for n in body_names])
        side = np.zeros(model.nbody, dtype=np.int8)
        for k, bodies in enumerate(mjcf.finger_bodies, start=1):
            for body in bodies:
                side[model.body(gripper_name(body)).id] = k
        pad = np.zeros(model.ngeom, dtype=bool)
        pad[[model.geom(gripper_name(n)).id for n in mjcf.pad_geoms]] = True
        objects: list[int] = []
        while True:
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, names.object_body(len(objects)))
            if bid < 0:
                break
            objects.append(bid)
        fingers = [j for j in range(model.njnt) if model.joint(j).name.startswith(GRIPPER_PREFIX)]
        object_body = np.array(objects, dtype=np.int64)
        geom_object = np.full(model.ngeom, -1, dtype=np.int64)
        for i, bid in enumerate(object_body):
            geom_object[model.geom_bodyid == bid] = i
        object_joints = [model.joint(names.object_joint(i)) for i in range(len(objects))]
        table = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, names.TABLE_GEOM)
        return RobotHandles(
            arm_qpos=np.array([j.qposadr[0] for j in arm_joints]),
            arm_dof=np.array([j.dofadr[0] for j in arm_joints]),
            arm_ctrl=np.array([model.actuator(n).id for n in ARM_ACTUATORS]),
            gripper=gripper,
            gripper_ctrl=actuator.id,
            finger_qpos=model.jnt_qposadr[fingers].copy(),
            finger_dof=model.jnt_dofadr[fingers].copy(),
            driver_dof=int(model.joint(gripper_name(mjcf.driver_joint)).dofadr[0]),
            pinch_site=model.site(pinch_site(gripper)).id,
            robot_geom=robot_body[model.geom_bodyid],
            pad_geom=pad,
            finger_side=side[model.geom_bodyid],
            geom_object=geom_object,
            table_geom=table,
            table_top_z=_table_top(model, table),
            object_body=object_body,
            object_qpos=np.array([j.qposadr[0] for j in object_joints], dtype=np.int64),
            object_dof=np.array([j.dofadr[0] for j in object_joints], dtype=np.int64),
        )

    @property
    def n_objects(self) -> int:
        return len(self.object_body)


def _table_top(model: mujoco.MjModel, table: int) -> float:
    """Highest point of the table geom (a plane's height, or a box's top face)."""
    if table < 0:
        return names.TABLE_TOP_Z
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    z = float(data.geom_xpos[table, 2])
    if model.geom_type[table] == mujoco.mjtGeom.mjGEOM_PLANE:
        return z
    R = data.geom_xmat[table].reshape(3, 3)
    return z + float(np.abs(R[2]) @ model.geom_size[table])
