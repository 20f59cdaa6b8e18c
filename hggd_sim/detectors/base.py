"""The detector interface: an observation in, a ranked batch of world-frame grasps out.

A detector is any object with

* ``name: str`` and ``privileged: bool`` class attributes;
* ``detect(obs, rng) -> Grasps``: grasps in the world frame, ranked best first (N = 0 is a
  valid answer, "no grasp found"); ``rng`` is its only source of randomness;
* optionally ``last_timings: dict[str, float]``, seconds per stage of the last call;
* optionally ``bind_gripper(gripper)``, where its grasps depend on the gripper's geometry:
  :func:`hggd_sim.detectors.registry.make_detector` hands it the task's
  :class:`~hggd_sim.grasp.gripper.GripperModel` once, before the first ``detect``.

Its grasps are raw: :func:`hggd_sim.detectors.registry.make_detector` follows it with its
policy's post-processing pipeline (:mod:`hggd_sim.postprocess`), whose wrapper also exposes
``last_removed``, the grasps each stage removed.

How the true scene reaches a privileged detector: the episode loop calls
``detector.bind_scene(scene)`` once per episode, before the first ``detect``, and only when
``detector.privileged`` is True; the scene is live, so ``detect`` reads the current object
poses and ``scene.active``. Privileged detectors get the full observation (with its
segmentation); every other detector gets ``obs.without_privileged()`` and never sees the
scene. :func:`bind_if_privileged` and :func:`observation_for` implement that rule, and
:func:`run_detect` applies both around one call.

A detector class built from a policy file (:mod:`hggd_sim.detectors.registry`) declares
its settings as a frozen dataclass in a class attribute ``Settings`` and takes one instance
as its only constructor argument; a class without ``Settings`` is built with no argument.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from hggd_sim.errors import HggdSimError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.render.observation import Observation

if TYPE_CHECKING:
    from hggd_sim.scene.scene import Scene


@runtime_checkable
class Detector(Protocol):
    """Maps one observation to grasps in the world frame, ranked best first."""

    name: str
    privileged: bool

    def detect(self, obs: Observation, rng: np.random.Generator) -> Grasps: ...


@runtime_checkable
class PrivilegedDetector(Detector, Protocol):
    """A detector that also reads the true scene, handed over by :meth:`bind_scene`."""

    def bind_scene(self, scene: Scene) -> None: ...


class DetectorError(HggdSimError):
    """A detector used wrongly (e.g. a privileged one without a scene) or a bad result."""


class StageTimer:
    """Wall-clock seconds per named stage; ``timings`` is what ``last_timings`` exposes."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - start


def bind_gripper_if_used(detector: Detector, gripper: GripperModel) -> None:
    """Hand ``gripper`` to ``detector`` if it has ``bind_gripper``."""
    bind = getattr(detector, "bind_gripper", None)
    if bind is not None:
        bind(gripper)


def bind_if_privileged(detector: Detector, scene: Scene) -> None:
    """Hand the true scene to ``detector`` if, and only if, it is privileged."""
    if detector.privileged:
        bind = getattr(detector, "bind_scene", None)
        if bind is None:
            raise DetectorError(f"detector '{detector.name}' is privileged but has no bind_scene")
        bind(scene)


def observation_for(detector: Detector, obs: Observation) -> Observation:
    """``obs`` for a privileged detector, ``obs.without_privileged()`` for any other."""
    return obs if detector.privileged else obs.without_privileged()


@dataclass(frozen=True)
class Detection:
    """One timed detector call.

    Attributes:
        grasps: the detector's ranked grasps (world frame).
        detect_s: wall time of the whole call, seconds.
        stage_s: the detector's ``last_timings`` after the call (empty if it has none).
        removed: per post-processing stage name, the grasps that stage removed (world frame;
            the detector's ``last_removed``, empty for a detector without a pipeline).
    """

    grasps: Grasps
    detect_s: float
    stage_s: dict[str, float]
    removed: dict[str, Grasps] = field(default_factory=dict)


def run_detect(
    detector: Detector, obs: Observation, rng: np.random.Generator, gripper: GripperModel
) -> Detection:
    """Call ``detector`` on the observation it may see, time it and check the result (widths
    up to ``gripper``'s stroke)."""
    start = time.perf_counter()
    grasps = detector.detect(observation_for(detector, obs), rng)
    detect_s = time.perf_counter() - start
    validate_grasps(grasps, gripper, detector.name)
    timings = dict(getattr(detector, "last_timings", {}) or {})
    return Detection(grasps, detect_s, timings, dict(getattr(detector, "last_removed", {}) or {}))


def validate_grasps(
    grasps: Grasps, gripper: GripperModel, source: str = "detector", atol: float = 1e-6
) -> None:
    """Raise :class:`DetectorError` unless ``grasps`` is a valid ranked batch.

    Valid: a :class:`Grasps`; finite; rotations orthonormal with determinant +1 (within
    ``atol``); bottom rows (0, 0, 0, 1); widths in (0, gripper.max_width_m]; scores non-increasing.
    """
    if not isinstance(grasps, Grasps):
        raise DetectorError(f"{source}: detect must return Grasps, got {type(grasps).__name__}")
    if len(grasps) == 0:
        return
    T, w, s = grasps.T_world_grasp, grasps.width_m, grasps.score
    if not (np.isfinite(T).all() and np.isfinite(w).all() and np.isfinite(s).all()):
        raise DetectorError(f"{source}: grasps hold NaN or inf")
    R = T[:, :3, :3]
    if np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max() > atol:
        raise DetectorError(f"{source}: grasp rotations are not orthonormal")
    if np.abs(np.linalg.det(R) - 1.0).max() > atol:
        raise DetectorError(f"{source}: grasp rotations must have determinant +1")
    if np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]).max() > atol:
        raise DetectorError(f"{source}: grasp transforms must end in the row (0, 0, 0, 1)")
    if (w <= 0).any() or (w > gripper.max_width_m + 1e-9).any():
        raise DetectorError(f"{source}: widths must lie in (0, {gripper.max_width_m}] m ({gripper.name})")
    if (np.diff(s) > 1e-12).any():
        raise DetectorError(f"{source}: grasps must be ranked by score, best first")
