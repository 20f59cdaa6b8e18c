"""Assemble the UR5e with a gripper at its flange, as an MjSpec.

Names in the compiled model carry the prefix :data:`PREFIX` (``ur5e/``) and the gripper's
``ur5e/gripper/``. The arm's names are here; the gripper's come from its model
(:class:`hggd_sim.grasp.gripper.GripperMjcf`), prefixed by :func:`gripper_name`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.robot.menagerie import UR5E_XML, menagerie_file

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
BASE_BODY = PREFIX + "base"


def gripper_name(name: str) -> str:
    """The scene-model name of the gripper element ``name`` (as in its MJCF file)."""
    return GRIPPER_PREFIX + name


def pinch_site(gripper: GripperModel) -> str:
    """The scene-model name of ``gripper``'s pinch site (the grasp origin)."""
    return gripper_name(gripper.mjcf.pinch_site)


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


def load_arm_with_gripper(gripper: GripperModel, pad_condim: int = 4, gravcomp: bool = True) -> mujoco.MjSpec:
    """The Menagerie UR5e spec with ``gripper``'s MJCF attached at ``attachment_site``.

    Args:
        gripper: the model whose ``mjcf`` names the file and its pad geoms.
        pad_condim: contact dimensionality of the finger pads. The 2F-85's stock pads use 3,
            which lets heavy objects swing in the grip; 4 adds torsional friction.
        gravcomp: compensate gravity on every robot body (MuJoCo ``body.gravcomp = 1``, a
            passive force). Without it the position servos sag by g(q)/kp, about 1 cm at
            the pinch site; with it they track the setpoints to well under a millimetre.
    """
    arm = mujoco.MjSpec.from_file(str(menagerie_file(UR5E_XML)))
    hand = mujoco.MjSpec.from_file(str(menagerie_file(gripper.mjcf.xml)))
    pads = set(gripper.mjcf.pad_geoms)
    missing = pads - {geom.name for geom in hand.geoms}
    if missing:
        raise ValueError(
            f"gripper model {gripper.name!r}: no pad geom {sorted(missing)} in {gripper.mjcf.xml}"
        )
    for geom in hand.geoms:
        if geom.name in pads:
            geom.condim = pad_condim
    _match_options(hand, arm)
    arm.attach(hand, site=arm.site("attachment_site"), prefix=GRIPPER_PREFIX.removeprefix(PREFIX))
    for body in arm.bodies:
        if body.name != "world":
            body.gravcomp = 1.0 if gravcomp else 0.0
    # The arm's own light targets the wrist and would follow the robot into every image.
    for light in list(arm.lights):
        arm.delete(light)
    return arm


def attach_robot(
    world: mujoco.MjSpec,
    placement: RobotPlacement,
    gripper: GripperModel,
    pad_condim: int = 4,
    gravcomp: bool = True,
) -> None:
    """Attach the arm and ``gripper`` to ``world`` at ``placement`` (in place).

    Solver options are not inherited from attached children: the caller sets them on the
    top spec (see :func:`hggd_sim.scene.physics.apply_contact_options`). ``pad_condim`` and
    ``gravcomp`` are passed to :func:`load_arm_with_gripper`.
    """
    arm = load_arm_with_gripper(gripper, pad_condim, gravcomp)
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
    data.ctrl[model.actuator(gripper_name(gripper.mjcf.actuator)).id] = gripper.ctrl_open
    mujoco.mj_forward(model, data)


def _match_options(child: mujoco.MjSpec, parent: mujoco.MjSpec) -> None:
    """Give the child the parent's solver options, so attaching reports no conflict.

    The parent's options win on attach anyway; this only silences MuJoCo's warning.
    """
    child.option.cone = parent.option.cone
    child.option.impratio = parent.option.impratio
    child.option.integrator = parent.option.integrator
    child.option.timestep = parent.option.timestep
