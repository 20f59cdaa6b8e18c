"""What flows between post-processing stages: grasps with their contact widths, and the context.

:class:`Candidates` is a :class:`~hggd_sim.grasp.grasps.Grasps` batch plus what the stages
need to know about each grasp besides its pose: the contact width (where the pads meet the
object, for the table checks) and whether a stage has moved it. :class:`StageContext` holds
the observation, the execution limits and the observed cloud, built once per call and only
when a stage asks for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from hggd_sim.detectors.cloud import CloudSettings, crop_to_workspace, cropped_world_points, voxel_downsample
from hggd_sim.detectors.filters import ExecutionLimits
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.mesh_antipodal import AntipodalConfig
from hggd_sim.render.observation import Observation

#: The narrowest jaw width a stage works with, metres.
MIN_WIDTH_M = 0.005
#: A jaw width is the contact distance plus this (the labels' margin,
#: :attr:`AntipodalConfig.width_margin_m`): the contact width of a detector that gives none.
CONTACT_MARGIN_M = AntipodalConfig().width_margin_m


@dataclass(frozen=True)
class Candidates:
    """N grasps between two stages.

    Attributes:
        grasps: world frame; ``width_m`` is the jaw width the checks use, in
            [MIN_WIDTH_M, gripper.max_width_m]; not necessarily ranked.
        contact_m: (N,) width at which the pads meet the object, metres.
        moved: (N,) bool, a stage has moved the grasp from where the detector put it.
    """

    grasps: Grasps
    contact_m: np.ndarray
    moved: np.ndarray

    @staticmethod
    def from_raw(raw: Grasps, gripper: GripperModel, contact_m: np.ndarray | None = None) -> Candidates:
        """Raw detector grasps: widths clipped to the 2F-85's range; the contact width is
        ``contact_m`` if the detector gave one, else the raw width less :data:`CONTACT_MARGIN_M`."""
        width = np.asarray(raw.width_m, dtype=np.float64)
        if contact_m is None:
            contact_m = np.maximum(width - CONTACT_MARGIN_M, MIN_WIDTH_M)
        contact_m = np.asarray(contact_m, dtype=np.float64)
        if contact_m.shape != width.shape:
            raise ValueError(f"contact_m must be {width.shape}, got {contact_m.shape}")
        grasps = Grasps(
            np.asarray(raw.T_world_grasp, dtype=np.float64),
            np.clip(width, MIN_WIDTH_M, gripper.max_width_m),
            np.asarray(raw.score, dtype=np.float64),
            raw.object_id,
        )
        return Candidates(grasps, contact_m, np.zeros(len(width), dtype=bool))

    def __len__(self) -> int:
        return len(self.grasps)

    def __getitem__(self, index) -> Candidates:
        return Candidates(self.grasps[index], self.contact_m[index], self.moved[index])

    @property
    def T(self) -> np.ndarray:
        """(N, 4, 4) world grasp frames."""
        return self.grasps.T_world_grasp

    @property
    def width_m(self) -> np.ndarray:
        return self.grasps.width_m

    def with_(
        self,
        T: np.ndarray | None = None,
        width_m: np.ndarray | None = None,
        score: np.ndarray | None = None,
        moved: np.ndarray | None = None,
    ) -> Candidates:
        """A copy with some arrays replaced (same N)."""
        g = self.grasps
        grasps = Grasps(
            g.T_world_grasp if T is None else T,
            g.width_m if width_m is None else width_m,
            g.score if score is None else score,
            g.object_id,
        )
        return replace(self, grasps=grasps, moved=self.moved if moved is None else moved)


@dataclass
class StageContext:
    """What every stage of one call may read.

    Attributes:
        obs: the observation the detector saw.
        gripper: the gripper the grasps are for (its stroke, pads and boxes).
        limits: the execution limits of the pipeline's region and table stages.
        cloud: how the observed cloud is cropped and voxelised.
        cloud_camera: (M, 3) camera-frame points the detector chose to check against (HGGD's
            sampled scene cloud), or None for every valid pixel.
        checks: the pipeline's check stages (:class:`~hggd_sim.postprocess.stage.CheckStage`),
            in order, for the stages that move grasps and must keep them passing.
    """

    obs: Observation
    gripper: GripperModel
    limits: ExecutionLimits = field(default_factory=ExecutionLimits)
    cloud: CloudSettings = field(default_factory=lambda: CloudSettings(voxel_m=0.005))
    cloud_camera: np.ndarray | None = None
    checks: tuple = ()

    def passes(self, cands: Candidates, names: tuple[str, ...] = ()) -> np.ndarray:
        """(N,) bool: ``cands`` pass every check stage of the pipeline (only those named in
        ``names``, if given)."""
        ok = np.ones(len(cands), dtype=bool)
        for stage in self.checks:
            if names and stage.name not in names:
                continue
            if ok.any():
                ok[ok] = stage.check(cands[ok], self)
        return ok

    @cached_property
    def points(self) -> np.ndarray:
        """(P, 3) the observed cloud, world frame, cropped and voxelised, metres."""
        if self.cloud_camera is None:
            world = cropped_world_points(self.obs, self.cloud, self.limits)
        else:
            world = crop_to_workspace(self.cloud_camera, self.obs.T_world_camera, self.cloud, self.limits)
        return voxel_downsample(world, self.cloud.voxel_m)

    @cached_property
    def tree(self) -> cKDTree:
        """A KD-tree over :attr:`points`."""
        return cKDTree(self.points)
