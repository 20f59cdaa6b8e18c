"""Assemble a scene as an MjSpec: table, temporary pile box, robot, camera, lights, objects.

Each object is a free body whose collision geoms are its convex hulls (group 3, hidden)
and whose visual geom is the prepared mesh (group 2, no collisions). Hull geoms share a
density chosen so that the body's mass is the object's ``mass_kg``; MuJoCo computes the
inertia from the hulls.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import mujoco
import numpy as np

from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.grippers import default_gripper
from hggd_sim.objects.library import SimObject, hull_volume
from hggd_sim.render.camera import CameraSpec, mujoco_from_opencv_camera
from hggd_sim.robot.arm import RobotPlacement, attach_robot
from hggd_sim.scene import names
from hggd_sim.scene.parking import PARK_CONTACT_BIT, PARK_ORIGIN, PARK_SPACING
from hggd_sim.scene.physics import PhysicsOptions, apply_contact_options
from hggd_sim.transforms import matrix_to_quat_wxyz

TABLE_HALF = (0.75, 0.55, 0.025)
TABLE_CENTER = (-0.20, 0.0, names.TABLE_TOP_Z - TABLE_HALF[2])
FLOOR_Z = -0.70
PILE_WALL_HEIGHT = 0.22
PILE_WALL_THICKNESS = 0.01
#: Removed objects are parked on a shelf far outside the camera's view (see parking.py).

_PALETTE = np.array(
    [
        [0.90, 0.30, 0.25],
        [0.25, 0.55, 0.90],
        [0.95, 0.75, 0.20],
        [0.35, 0.75, 0.35],
        [0.70, 0.40, 0.80],
        [0.95, 0.55, 0.15],
        [0.30, 0.80, 0.80],
        [0.85, 0.45, 0.60],
        [0.60, 0.60, 0.25],
        [0.55, 0.35, 0.20],
    ]
)


def object_color(name: str) -> np.ndarray:
    """A stable colour per object name (RGBA)."""
    idx = hashlib.sha256(name.encode()).digest()[0] % len(_PALETTE)
    return np.append(_PALETTE[idx], 1.0)


def _add_park_shelf(spec: mujoco.MjSpec, num_objects: int) -> None:
    length = PARK_SPACING * max(num_objects, 1)
    spec.worldbody.add_geom(
        name="park_shelf",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[length / 2 + 0.3, 0.3, 0.02],
        pos=[PARK_ORIGIN[0] + length / 2, PARK_ORIGIN[1], PARK_ORIGIN[2] - 0.02],
        contype=PARK_CONTACT_BIT,
        conaffinity=PARK_CONTACT_BIT,
        group=1,
    )


def _add_table(spec: mujoco.MjSpec) -> None:
    wb = spec.worldbody
    wb.add_geom(
        name=names.TABLE_GEOM,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(TABLE_HALF),
        pos=list(TABLE_CENTER),
        rgba=[0.55, 0.45, 0.35, 1.0],
        friction=[1.0, 0.005, 0.0001],
    )
    wb.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3, 3, 0.1],
        pos=[0, 0, FLOOR_Z],
        rgba=[0.3, 0.3, 0.32, 1.0],
    )


def _add_pile_box(spec: mujoco.MjSpec, inner_half: float) -> None:
    """Four walls around the origin; removed after the drop by disabling their contacts."""
    h, t = PILE_WALL_HEIGHT / 2, PILE_WALL_THICKNESS / 2
    walls = {
        "px": ([inner_half + t, 0, h], [t, inner_half + 2 * t, h]),
        "nx": ([-inner_half - t, 0, h], [t, inner_half + 2 * t, h]),
        "py": ([0, inner_half + t, h], [inner_half + 2 * t, t, h]),
        "ny": ([0, -inner_half - t, h], [inner_half + 2 * t, t, h]),
    }
    for key, (pos, size) in walls.items():
        spec.worldbody.add_geom(
            name=f"{names.PILE_BOX_PREFIX}{key}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=pos,
            size=size,
            rgba=[0.8, 0.8, 0.9, 0.3],
            group=1,
        )


def _add_camera(spec: mujoco.MjSpec, camera: CameraSpec) -> None:
    T = mujoco_from_opencv_camera(camera.T_world_camera())
    spec.worldbody.add_camera(
        name=names.CAMERA,
        pos=list(T[:3, 3]),
        quat=list(matrix_to_quat_wxyz(T[:3, :3])),
        fovy=camera.fovy_deg,
    )
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, camera.width)
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, camera.height)
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 0


def _add_lights(spec: mujoco.MjSpec) -> None:
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    spec.worldbody.add_light(
        name="top",
        pos=[0.2, 0.0, 1.5],
        dir=[-0.1, 0.0, -1.0],
        castshadow=False,
        diffuse=[0.5, 0.5, 0.5],
    )


def _add_object(
    spec: mujoco.MjSpec,
    i: int,
    obj: SimObject,
    pos: np.ndarray,
    quat: np.ndarray,
    physics: PhysicsOptions,
) -> None:
    body = spec.worldbody.add_body(name=names.object_body(i), pos=list(pos), quat=list(quat))
    body.add_freejoint(name=names.object_joint(i))
    total_volume = sum(hull_volume(h) for h in obj.hulls)
    density = obj.mass_kg / total_volume
    for k, hull in enumerate(obj.hulls):
        mesh_name = f"{names.object_body(i)}/hull_mesh_{k:02d}"
        spec.add_mesh(name=mesh_name, uservert=hull.astype(np.float32).ravel().tolist())
        body.add_geom(
            name=names.object_geom(i, k),
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh_name,
            density=density,
            friction=[obj.friction, 0.005, 0.0001],
            solref=list(physics.object_solref),
            group=3,
            rgba=[0.5, 0.5, 0.5, 0.5],
        )
    visual = f"{names.object_body(i)}/visual_mesh"
    spec.add_mesh(
        name=visual,
        uservert=obj.mesh.vertices.astype(np.float32).ravel().tolist(),
        userface=obj.mesh.faces.astype(np.int32).ravel().tolist(),
    )
    body.add_geom(
        name=f"{names.object_body(i)}/visual",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=visual,
        contype=0,
        conaffinity=0,
        group=2,
        density=0.0,
        rgba=list(object_color(obj.name)),
    )


def build_spec(
    objects: Sequence[SimObject],
    poses: Sequence[tuple[np.ndarray, np.ndarray]],
    camera: CameraSpec,
    physics: PhysicsOptions,
    robot: RobotPlacement | None,
    pile_box_half: float | None = None,
    gripper: GripperModel | None = None,
) -> mujoco.MjSpec:
    """The whole scene. ``poses`` are (pos (3,), quat wxyz (4,)) initial object poses; the
    robot (where ``robot`` is given) carries ``gripper`` (None: the registry's default)."""
    spec = mujoco.MjSpec()
    spec.modelname = "hggd_sim_scene"
    spec.compiler.autolimits = True
    apply_contact_options(spec, physics)
    _add_table(spec)
    _add_lights(spec)
    _add_camera(spec, camera)
    if pile_box_half is not None:
        _add_pile_box(spec, pile_box_half)
    if robot is not None:
        attach_robot(spec, robot, gripper if gripper is not None else default_gripper())
    _add_park_shelf(spec, len(objects))
    for i, (obj, (pos, quat)) in enumerate(zip(objects, poses)):
        _add_object(spec, i, obj, pos, quat, physics)
    return spec
