"""Grasp detectors: the interface, the geometric baselines (oracle, antipodal, random), policies.

Import a detector through :func:`hggd_sim.detectors.registry.make_detector` (or its module);
this package imports none of them, so an unused detector's dependencies are never loaded.
"""

from hggd_sim.detectors.base import Detector, PrivilegedDetector

__all__ = ["Detector", "PrivilegedDetector"]
