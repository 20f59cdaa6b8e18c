"""Assemble the UR5e with the Robotiq 2F-85 at its flange, as an MjSpec.

Names in the compiled model carry the prefix :data:`PREFIX` (``ur5e/``) and the gripper's
``ur5e/gripper/``. Everything a controller needs to look up is named here, once.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85
from hggd_sim.robot.menagerie import GRIPPER_XML, UR5E_XML, menagerie_file

PREFIX = "ur5e/"
GRIPPER_PREFIX = PREFIX + "gripper/"
ARM_JOINTS = tuple(
    PREFIX + n
    for n in (
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    )
)
ARM_ACTUATORS = tuple(
    PREFIX + n for n in ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
)
GRIPPER_ACTUATOR = GRIPPER_PREFIX + "fingers_actuator"
PINCH_SITE = GRIPPER_PREFIX + "pinch"
BASE_BODY = PREFIX + "base"
GRIPPER_BASE_BODY = GRIPPER_PREFIX + "base"
PAD_GEOMS = tuple(GRIPPER_PREFIX + f"{side}_pad{i}" for side in ("left", "right") for i in (1, 2))

#: The model of the gripper :func:`attach_robot` builds (Menagerie's 2F-85, :data:`GRIPPER_XML`);
#: an episode's task must name this one (:class:`hggd_sim.protocol.stepper.EpisodeStepper` checks).
ATTACHED_GRIPPER: GripperModel = ROBOTIQ_2F85


@dataclass(frozen=True)
class RobotPlacement:
    """Where the robot base stands in the world.

    Attributes:
        base_pos: (3,) metres, world frame.
        base_yaw: rotation about world z in radians of the attachment frame. Menagerie's
            base already turns the arm by pi, so pi makes the arm's zero pose reach along
            world +x, towards the workspace.
        home_q: (6,) arm joint angles in radians of the home pose.
    """

    base_pos: tuple[float, float, float] = (-0.62, 0.0, 0.0)
    base_yaw: float = float(np.pi)
    home_q: tuple[float, ...] = (0.0, -1.9, 1.9, -1.571, -1.571, 0.0)


def load_arm_with_gripper(pad_condim: int = 4, gravcomp: bool = True) -> mujoco.MjSpec:
    """The Menagerie UR5e spec with the 2F-85 attached at ``attachment_site``.

    Args:
        pad_condim: contact dimensionality of the finger pads. The stock pads use 3, which
            lets heavy objects swing in the grip; 4 adds torsional friction.
        gravcomp: compensate gravity on every robot body (MuJoCo ``body.gravcomp = 1``, a
            passive force). Without it the position servos sag by g(q)/kp, about 1 cm at
            the pinch site; with it they track the setpoints to well under a millimetre.
    """
    arm = mujoco.MjSpec.from_file(str(menagerie_file(UR5E_XML)))
    gripper = mujoco.MjSpec.from_file(str(menagerie_file(GRIPPER_XML)))
    for geom in gripper.geoms:
        if geom.name.endswith(("_pad1", "_pad2")):
            geom.condim = pad_condim
    _match_options(gripper, arm)
    arm.attach(gripper, site=arm.site("attachment_site"), prefix="gripper/")
    for body in arm.bodies:
        if body.name != "world":
            body.gravcomp = 1.0 if gravcomp else 0.0
    # The arm's own light targets the wrist and would follow the robot into every image.
    for light in list(arm.lights):
        arm.delete(light)
    return arm


def attach_robot(
    world: mujoco.MjSpec, placement: RobotPlacement, pad_condim: int = 4, gravcomp: bool = True
) -> None:
    """Attach the arm and gripper to ``world`` at ``placement`` (in place).

    Solver options are not inherited from attached children: the caller sets them on the
    top spec (see :func:`hggd_sim.scene.physics.apply_contact_options`). ``pad_condim`` and
    ``gravcomp`` are passed to :func:`load_arm_with_gripper`.
    """
    arm = load_arm_with_gripper(pad_condim, gravcomp)
    _match_options(arm, world)
    half = 0.5 * placement.base_yaw
    # Menagerie's base body carries quat (0, 0, 0, -1); a frame yaw composes with it.
    frame = world.worldbody.add_frame(
        pos=list(placement.base_pos), quat=[np.cos(half), 0.0, 0.0, np.sin(half)]
    )
    world.attach(arm, prefix=PREFIX, frame=frame)


def set_home(
    model: mujoco.MjModel, data: mujoco.MjData, placement: RobotPlacement, gripper: GripperModel
) -> None:
    """Put the arm in its home pose with ``gripper`` open, and hold it there."""
    for name, q in zip(ARM_JOINTS, placement.home_q, strict=True):
        data.qpos[model.joint(name).qposadr[0]] = q
    for name, q in zip(ARM_ACTUATORS, placement.home_q, strict=True):
        data.ctrl[model.actuator(name).id] = q
    data.ctrl[model.actuator(GRIPPER_ACTUATOR).id] = gripper.ctrl_open
    mujoco.mj_forward(model, data)


def _match_options(child: mujoco.MjSpec, parent: mujoco.MjSpec) -> None:
    """Give the child the parent's solver options, so attaching reports no conflict.

    The parent's options win on attach anyway; this only silences MuJoCo's warning.
    """
    child.option.cone = parent.option.cone
    child.option.impratio = parent.option.impratio
    child.option.integrator = parent.option.integrator
    child.option.timestep = parent.option.timestep
