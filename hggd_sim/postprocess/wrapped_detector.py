"""A detector with its policy's pipeline: the detector's raw grasps in, the pipeline's out.

:func:`hggd_sim.detectors.registry.make_detector` wraps every detector, registered or a
``module:Class`` plug-in, in a :class:`PostProcessedDetector`. The detector's ``detect``
returns its raw grasps (world frame, any order); it may also leave, for the last call,

* ``last_contact_m``: (N,) the contact widths of its raw grasps (else the width less the
  labels' margin, :data:`~hggd_sim.postprocess.candidates.CONTACT_MARGIN_M`);
* ``last_cloud_camera``: (M, 3) camera-frame points the cloud stages check against (else
  every valid pixel of the observation).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hggd_sim.detectors.base import Detector
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.postprocess.pipeline import Pipeline
from hggd_sim.render.observation import Observation


class PostProcessedDetector:
    """``detector`` followed by ``pipeline``; every other attribute is the detector's.

    Attributes:
        detector: the wrapped detector.
        pipeline: its policy's pipeline.
        gripper: the gripper the pipeline checks the grasps for.
        last_raw: the detector's raw grasps of the last call.
        last_removed: per stage name, the grasps the stage removed in the last call (world).
        last_timings: the detector's stage seconds and the pipeline's, by stage name.
    """

    def __init__(self, detector: Detector, pipeline: Pipeline, gripper: GripperModel) -> None:
        self.detector = detector
        self.pipeline = pipeline
        self.gripper = gripper
        self.name: str = detector.name
        self.privileged: bool = detector.privileged
        self.last_raw: Grasps = Grasps.empty()
        self.last_removed: dict[str, Grasps] = {}
        self.last_timings: dict[str, float] = {}

    def __getattr__(self, attr: str) -> Any:  # the detector's settings, traces, bind_scene
        if attr == "detector":
            raise AttributeError(attr)
        return getattr(self.detector, attr)

    def detect(self, obs: Observation, rng: np.random.Generator) -> Grasps:
        for attr in ("last_contact_m", "last_cloud_camera"):
            if hasattr(self.detector, attr):
                setattr(self.detector, attr, None)
        raw = self.detector.detect(obs, rng)
        contact = getattr(self.detector, "last_contact_m", None)
        cloud = getattr(self.detector, "last_cloud_camera", None)
        result = self.pipeline.run(raw, obs, contact, cloud, gripper=self.gripper)
        self.last_raw, self.last_removed = raw, result.removed
        timings = dict(getattr(self.detector, "last_timings", {}) or {})
        for name, seconds in result.stage_s.items():
            timings[f"post.{name}"] = seconds
        self.last_timings = timings
        return result.grasps
