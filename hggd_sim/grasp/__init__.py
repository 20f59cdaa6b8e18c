"""Grasp geometry: the Grasps type, frames, gripper model, collision, antipodal scoring, NMS."""

from hggd_sim.grasp.grasps import Grasps

__all__ = ["Grasps"]
