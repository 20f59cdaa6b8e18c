"""A parallel-jaw gripper as a model: stroke, pads, collision boxes in the grasp frame.

Every box is axis-aligned in the grasp frame (x approach, y closing, z height; origin at the
pinch site midway between the pads, see :mod:`hggd_sim.grasp.frames`), so a grasp pose turns
them all into oriented boxes in the world at once. A :class:`GripperModel` is one gripper's
numbers and its box geometry as a function of the opening; the code that checks, samples or
executes grasps receives it. The Robotiq 2F-85 the project simulates is
:data:`hggd_sim.grasp.robotiq_2f85.ROBOTIQ_2F85`; tasks name theirs through the registry
:mod:`hggd_sim.grasp.grippers`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hggd_sim.grasp.frames import T_PINCH_GRASP
from hggd_sim.transforms import invert


@dataclass(frozen=True)
class GripperBoxes:
    """Boxes of a gripper in the grasp frame, axis-aligned with it.

    Attributes:
        names: the B box names (:attr:`GripperModel.box_names`).
        center: (..., B, 3) box centres, grasp frame, metres.
        half_extent: (..., B, 3) half sizes along grasp x, y, z, metres.
    """

    names: tuple[str, ...]
    center: np.ndarray
    half_extent: np.ndarray

    @property
    def lower(self) -> np.ndarray:
        """(..., B, 3) minimum corners."""
        return self.center - self.half_extent

    @property
    def upper(self) -> np.ndarray:
        """(..., B, 3) maximum corners."""
        return self.center + self.half_extent

    def corners(self) -> np.ndarray:
        """(..., B, 8, 3) box corners in the grasp frame."""
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
        return self.center[..., None, :] + signs * self.half_extent[..., None, :]


@dataclass(frozen=True)
class GripperMjcf:
    """What the simulation takes from a gripper's MJCF file; names as in the file, unprefixed.

    :func:`hggd_sim.robot.arm.attach_robot` attaches the file's model at the arm's flange
    site and prefixes every name (``ur5e/gripper/``); the robot handles find these in it.

    Attributes:
        xml: the file relative to the Menagerie root (``robotiq_2f85/2f85.xml``, found by
            :func:`hggd_sim.robot.menagerie.menagerie_file`).
        base_body: the body that mounts on the flange (the frame of ``pinch_in_base_m``).
        pinch_site: the site at the grasp origin, midway between the pads.
        actuator: the one actuator that opens and closes the fingers (``ctrl_open`` and
            ``ctrl_closed`` of the model are its commands).
        pad_geoms: the finger-pad collision geoms; their contact dimensionality is set on
            attaching.
        finger_bodies: (left, right) distal finger bodies, rigid with the pads: an object
            touching both sides is between the fingers.
        driver_joint: a finger joint that stops when the fingers do.
    """

    xml: str
    base_body: str
    pinch_site: str
    actuator: str
    pad_geoms: tuple[str, ...]
    finger_bodies: tuple[tuple[str, ...], tuple[str, ...]]
    driver_joint: str

    def __post_init__(self) -> None:
        where = f"gripper MJCF {self.xml!r}"
        if not self.xml.endswith(".xml"):
            raise ValueError(f"{where}: xml must name an .xml file")
        if not self.pad_geoms:
            raise ValueError(f"{where}: pad_geoms must name at least one geom")
        if len(self.finger_bodies) != 2 or not all(self.finger_bodies):
            raise ValueError(f"{where}: finger_bodies must be (left, right), each naming a body")


#: (width_m (...,), already clipped to [0, max_gap_m]) -> (lower, upper), each (..., B, 3),
#: grasp frame, metres.
BoxGeometry = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
#: (width_m (...,), already clipped) -> (...,) grasp-frame x of the fingertips, metres.
TipGeometry = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class GripperModel:
    """One parallel-jaw gripper, as every collision test, sampler and executor sees it.

    Attributes:
        name: a short identifier (``robotiq-2f85``).
        max_width_m: the largest usable opening between the pad faces (the rated stroke).
        max_gap_m: the opening at full open as modelled, metres; wider requests are clipped.
        pad_size_m: pad size in the grasp frame, metres: (x approach length, y thickness,
            z height).
        palm_face_x_m: grasp-frame x of the palm face on the approach axis (negative: behind
            the pinch site), metres.
        fingertip_advance_m: how far the fingertips move along the approach while closing
            from fully open, metres.
        box_names: the B box names, in the order of :attr:`GripperBoxes.center`; "right"
            is grasp +y.
        pad_boxes: indices of the (+y, -y) pads in ``box_names``.
        ctrl_open, ctrl_closed: the simulated actuator's commands for open and closed.
        pinch_in_base_m: distance of the pinch site (the grasp origin) from the gripper's
            base body along its approach axis, metres.
        mjcf: the simulated model's file and element names (:class:`GripperMjcf`).
        digest: a hash of every number the boxes are made from (:func:`geometry_digest`);
            caches, labels and runs record it, so a changed model never reads old entries.
        box_geometry: the boxes at an opening (:data:`BoxGeometry`).
        tip_geometry: the fingertips' x at an opening (:data:`TipGeometry`).
    """

    name: str
    max_width_m: float
    max_gap_m: float
    pad_size_m: tuple[float, float, float]
    palm_face_x_m: float
    fingertip_advance_m: float
    box_names: tuple[str, ...]
    pad_boxes: tuple[int, int]
    ctrl_open: float
    ctrl_closed: float
    pinch_in_base_m: float
    mjcf: GripperMjcf
    digest: str
    box_geometry: BoxGeometry
    tip_geometry: TipGeometry

    def __post_init__(self) -> None:
        where = f"gripper model {self.name!r}"
        if not 0.0 < self.max_width_m <= self.max_gap_m:
            raise ValueError(
                f"{where}: need 0 < max_width_m <= max_gap_m, got {self.max_width_m}, {self.max_gap_m}"
            )
        if len(self.pad_size_m) != 3 or min(self.pad_size_m) <= 0.0:
            raise ValueError(f"{where}: pad_size_m must be three positive lengths, got {self.pad_size_m}")
        if len(set(self.box_names)) != len(self.box_names):
            raise ValueError(f"{where}: box_names must be distinct")
        if self.pinch_in_base_m <= 0.0:
            raise ValueError(f"{where}: pinch_in_base_m must be positive, got {self.pinch_in_base_m}")
        if len(self.pad_boxes) != 2 or not all(0 <= i < len(self.box_names) for i in self.pad_boxes):
            raise ValueError(f"{where}: pad_boxes must be two indices into box_names, got {self.pad_boxes}")

    def T_base_grasp(self) -> np.ndarray:
        """(4, 4) maps grasp-frame points to the gripper's base body frame."""
        T_base_pinch = np.eye(4)
        T_base_pinch[2, 3] = self.pinch_in_base_m
        return T_base_pinch @ T_PINCH_GRASP

    def T_grasp_base(self) -> np.ndarray:
        """(4, 4) maps the gripper's base body points to grasp-frame points."""
        return invert(self.T_base_grasp())

    def clip_opening(self, width_m: np.ndarray | float) -> np.ndarray:
        """(...,) openings clipped to what the pads can do, [0, max_gap_m], float64."""
        return np.clip(np.asarray(width_m, dtype=np.float64), 0.0, self.max_gap_m)

    def boxes(self, width_m: np.ndarray | float) -> GripperBoxes:
        """The collision geometry as boxes at an opening.

        Args:
            width_m: (...,) opening between the pad faces, metres; clipped to
                [0, max_gap_m]. The pad inner faces lie at grasp y = +-width/2.

        Returns:
            GripperBoxes with center and half_extent of shape (..., B, 3).
        """
        lower, upper = self.box_geometry(self.clip_opening(width_m))
        return GripperBoxes(self.box_names, 0.5 * (lower + upper), 0.5 * (upper - lower))

    def fingertip_x_m(self, width_m: np.ndarray | float) -> np.ndarray:
        """(...,) grasp-frame x of the fingertips at an opening (clipped as in :meth:`boxes`)."""
        return self.tip_geometry(self.clip_opening(width_m))


def geometry_digest(numbers: dict[str, Any]) -> str:
    """A 12-hex-digit hash of the JSON of the numbers a gripper's boxes are made from."""
    return hashlib.sha256(json.dumps(numbers, sort_keys=True).encode()).hexdigest()[:12]
