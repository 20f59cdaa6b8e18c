"""Which recording entity each part of a MuJoCo scene becomes, named as a user names it.

- the world body's visual geoms (the table) are static meshes at ``world/scene/<geom>``;
  the floor and helper geometry (the parking shelf of removed objects) are left out;
- object ``i`` (body ``object_{i:02d}``) is ``world/objects/<object name>``, with its name,
  set, mass and index as properties shown on hover; a name used twice gets ``#i`` appended;
- every other body (the UR5e links, the 2F-85 links) is ``world/robot/<body name>``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np

from hggd_sim.scene import names
from hggd_sim.viz import entities as ent
from hggd_sim.viz.archetypes import BodyMesh
from hggd_sim.viz.mujoco_meshes import visual_meshes, world_geom_meshes

#: World geoms left out: helper geometry (the parking shelf of removed objects) and the
#: floor, a 6 m plane that would set the 3-D view's bounds far wider than the workspace.
HELPER_GEOMS = ("park_shelf", "floor")


class HasObjects(Protocol):
    """A built scene (:class:`hggd_sim.scene.scene.Scene`): model, data and its objects."""

    model: mujoco.MjModel
    data: mujoco.MjData
    objects: list


@dataclass(frozen=True)
class MovingBody:
    """A body whose pose is recorded over time.

    Attributes:
        body: the MuJoCo body name.
        body_id: its MuJoCo body id.
        path: its entity path, as parts.
        mesh: its visual mesh in the body frame.
        properties: name -> value shown on hover (objects only; empty for robot links).
        object_index: the scene's object index, or None for a robot link.
    """

    body: str
    body_id: int
    path: list[str]
    mesh: BodyMesh
    properties: dict[str, str | float | int] = field(default_factory=dict)
    object_index: int | None = None


@dataclass(frozen=True)
class SceneLayout:
    """The static meshes (world frame) and the moving bodies of one scene."""

    fixed: dict[str, BodyMesh]
    bodies: list[MovingBody]

    def object_path(self, index: int) -> list[str]:
        """The entity path of object ``index``."""
        for b in self.bodies:
            if b.object_index == index:
                return b.path
        raise KeyError(f"no object {index} in the layout")

    def body_ids(self) -> np.ndarray:
        """(B,) MuJoCo body ids of :attr:`bodies`, in order."""
        return np.array([b.body_id for b in self.bodies], dtype=np.int64)


def object_entity_names(object_names: list[str]) -> list[str]:
    """One entity name per object: its own name, with ``#i`` appended where a name repeats."""
    counts: dict[str, int] = {}
    for n in object_names:
        counts[n] = counts.get(n, 0) + 1
    return [n if counts[n] == 1 else f"{n}#{i}" for i, n in enumerate(object_names)]


def scene_layout(scene: HasObjects, max_group: int = 2) -> SceneLayout:
    """The layout of a built scene (see the module docstring)."""
    model = scene.model
    fixed = world_geom_meshes(model, max_group, skip=HELPER_GEOMS)
    entity_names = object_entity_names([o.name for o in scene.objects])
    bodies = []
    for body, mesh in visual_meshes(model, max_group, world_body=False).items():
        body_id = int(model.body(body).id)
        i = names.object_index(body)
        if i is None or i >= len(scene.objects):
            bodies.append(MovingBody(body, body_id, ent.child(ent.ROBOT, body), mesh))
            continue
        obj = scene.objects[i]
        properties = {
            "name": obj.name,
            "set": obj.set_name,
            "mass_kg": float(model.body_mass[body_id]),
            "index": i,
            "body": body,
        }
        path = ent.child(ent.OBJECTS, entity_names[i])
        bodies.append(MovingBody(body, body_id, path, mesh, properties, i))
    return SceneLayout(fixed, bodies)
