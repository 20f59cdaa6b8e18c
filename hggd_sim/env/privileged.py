"""The privileged state of a live scene, read through dm-control's named views.

A :class:`dm_control.mujoco.Physics` wraps the scene's own ``MjData`` (no copy), so
``physics.named.data.qpos["object_03/free"]`` is object 3's free-joint pose at this instant,
addressed by the body and joint names of :mod:`hggd_sim.scene.names`. The view only reads:
the wrapper is built without dm-control's ``mj_forward`` at load, so wrapping a scene leaves
its state, and every attempt after it, exactly as ``hggd-sim run`` has them.
"""

from __future__ import annotations

import numpy as np
from dm_control.mujoco import engine, wrapper

from hggd_sim.scene import names
from hggd_sim.scene.scene import Scene

#: The identity pose (x, y, z, qw, qx, qy, qz) of an object slot the scene does not fill.
EMPTY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


class _ReadOnlyPhysics(engine.Physics):
    """dm-control's Physics without its ``mj_forward`` on load: this view never changes the state."""

    def after_reset(self) -> None:
        pass


class PrivilegedView:
    """Object names, poses and presence of one scene, padded to ``slots`` objects.

    Args:
        scene: the live scene (its ``data`` is read, never written).
        slots: the number of object slots (the task's largest object count).
    """

    def __init__(self, scene: Scene, slots: int) -> None:
        if scene.num_objects > slots:
            raise ValueError(f"the scene has {scene.num_objects} objects, more than the {slots} slots")
        self.scene, self.slots = scene, slots
        self.physics = _ReadOnlyPhysics(wrapper.MjData(scene.data))
        self._joints = [names.object_joint(i) for i in range(scene.num_objects)]

    def object_names(self) -> np.ndarray:
        """(slots,) str: the objects' names, "" for an empty slot."""
        out = np.full(self.slots, "", dtype=object)
        out[: self.scene.num_objects] = [o.name for o in self.scene.objects]
        return out.astype(str)

    def object_poses(self) -> np.ndarray:
        """(slots, 7) float64: each object's centre-of-mass pose, xyz (m) + wxyz quaternion,
        in the world frame; :data:`EMPTY_POSE` for an empty slot."""
        poses = np.tile(EMPTY_POSE, (self.slots, 1))
        if self._joints:
            poses[: len(self._joints)] = self.physics.named.data.qpos[self._joints].reshape(-1, 7)
        return poses

    def object_present(self) -> np.ndarray:
        """(slots,) bool: whether each object is still in the scene (not grasped or knocked off)."""
        present = np.zeros(self.slots, dtype=bool)
        present[: self.scene.num_objects] = self.scene.active
        return present
