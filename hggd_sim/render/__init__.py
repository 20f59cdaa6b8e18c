"""Observations: off-screen RGB-D rendering, intrinsics, back-projection, depth noise."""

from hggd_sim.render.observation import Observation

__all__ = ["Observation"]
