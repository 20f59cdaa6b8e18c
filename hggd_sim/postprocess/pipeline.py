"""A policy's post-processing: its stages in order, built from ``[[pipeline]]`` TOML tables.

A policy file lists its stages::

    [[pipeline]]
    stage = "execution_region"
    max_approach_deg = 60.0        # that stage's settings; fields left out keep their defaults
    [[pipeline]]
    stage = "nms"

A policy without ``pipeline`` gets :data:`DEFAULT_PIPELINE`; ``pipeline = []`` is none at
all. ``[pipeline_cloud]`` (:class:`~hggd_sim.detectors.cloud.CloudSettings`) sets how the
observed cloud of the cloud stages is cropped and voxelised (5 mm voxels by default).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hggd_sim.config import from_table, to_table
from hggd_sim.detectors.cloud import CloudSettings
from hggd_sim.detectors.filters import ExecutionLimits
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.postprocess.candidates import Candidates, StageContext
from hggd_sim.postprocess.centring import Centring
from hggd_sim.postprocess.collision import CloudCollision, OpenGripper
from hggd_sim.postprocess.fingers import FingerClearance, FingerStage, OcclusionBand, Opening
from hggd_sim.postprocess.ranking import Nms, RankMovedLast, TopK
from hggd_sim.postprocess.region import ExecutionRegion, TableClearance
from hggd_sim.postprocess.repair import Repair
from hggd_sim.postprocess.stage import CheckStage, Stage
from hggd_sim.render.observation import Observation

#: Every stage a policy may name, by name.
STAGES: dict[str, type[Stage]] = {
    cls.name: cls
    for cls in (
        ExecutionRegion,
        TableClearance,
        CloudCollision,
        OpenGripper,
        FingerClearance,
        OcclusionBand,
        Repair,
        Centring,
        RankMovedLast,
        Nms,
        TopK,
        Opening,
    )
}
#: The stages every policy gets unless it lists its own (the paper's post-processing).
DEFAULT_STAGES: tuple[str, ...] = (
    "execution_region",
    "table_clearance",
    "cloud_collision",
    "open_gripper",
    "nms",
    "top_k",
)


def is_check(stage: Stage) -> bool:
    """Stages whose check every moved grasp must pass (repair and centring consult them)."""
    return isinstance(stage, (CheckStage, FingerStage, TableClearance))


@dataclass(frozen=True)
class PipelineResult:
    """One run of a pipeline.

    Attributes:
        grasps: the ranked grasps returned (world frame).
        removed: per stage name, the grasps that stage removed (world frame, as they were
            when it removed them; a stage named twice has both parts); every stage of the
            pipeline has an entry, empty where it removed none.
        stage_s: wall seconds per stage name.
    """

    grasps: Grasps
    removed: dict[str, Grasps]
    stage_s: dict[str, float]


@dataclass(frozen=True)
class Pipeline:
    """Stages run in order on a detector's raw grasps.

    Attributes:
        stages: the stage instances, in order.
        cloud: the observed cloud of the cloud stages.
    """

    stages: tuple[Stage, ...] = ()
    cloud: CloudSettings = field(default_factory=lambda: CloudSettings(voxel_m=0.005))

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.stages]

    def limits(self) -> ExecutionLimits:
        """The execution limits the region and table stages make up (defaults where absent)."""
        changes: dict[str, Any] = {}
        for stage in self.stages:
            if isinstance(stage, (ExecutionRegion, TableClearance)):
                changes.update(to_table(stage.settings))
        changes = {k: tuple(map(tuple, v)) if k == "workspace_xy_m" else v for k, v in changes.items()}
        return ExecutionLimits(**changes)

    def context(
        self, obs: Observation, cloud_camera: np.ndarray | None = None, *, gripper: GripperModel
    ) -> StageContext:
        checks = tuple(s for s in self.stages if is_check(s))
        return StageContext(obs, gripper, self.limits(), self.cloud, cloud_camera, checks)

    def run(
        self,
        raw: Grasps,
        obs: Observation,
        contact_m: np.ndarray | None = None,
        cloud_camera: np.ndarray | None = None,
        *,
        gripper: GripperModel,
    ) -> PipelineResult:
        """Post-process a detector's raw grasps.

        Args:
            raw: (N) world-frame grasps in any order; widths are clipped to the gripper's range.
            obs: the observation the detector saw.
            contact_m: (N,) the contact widths, if the detector knows them (else the width
                less the labels' margin).
            cloud_camera: (M, 3) camera-frame points to check against instead of every valid
                pixel (HGGD's sampled scene cloud).
            gripper: the gripper that executes the grasps.
        """
        cands = Candidates.from_raw(raw, gripper, contact_m)
        ctx = self.context(obs, cloud_camera, gripper=gripper)
        removed: dict[str, list[Grasps]] = {s.name: [] for s in self.stages}
        stage_s: dict[str, float] = {}
        for stage in self.stages:
            start = time.perf_counter()
            out = stage.apply(cands, ctx)
            stage_s[stage.name] = stage_s.get(stage.name, 0.0) + time.perf_counter() - start
            removed[stage.name].append(out.removed)
            cands = out.kept
        return PipelineResult(
            cands.grasps.sorted(), {k: Grasps.concatenate(v) for k, v in removed.items()}, stage_s
        )

    def to_table(self) -> dict[str, Any]:
        """The pipeline as JSON-able values (for a run's ``config.json``)."""
        stages = [{"stage": s.name, **to_table(s.settings)} for s in self.stages]
        return {"pipeline": stages, "pipeline_cloud": to_table(self.cloud)}


def stage_from_table(table: Any, source: str, index: int) -> Stage:
    """One stage from its ``[[pipeline]]`` table; errors name ``pipeline[index].<field>``."""
    prefix = f"pipeline[{index}]."
    if not isinstance(table, dict):
        raise ConfigError(source, f"pipeline[{index}]", f"must be a table, got {type(table).__name__}")
    name = table.get("stage")
    if name is None:
        raise ConfigError(source, prefix + "stage", f"missing; valid stages: {', '.join(sorted(STAGES))}")
    if name not in STAGES:
        raise ConfigError(
            source, prefix + "stage", f"unknown stage {name!r}; valid stages: {', '.join(sorted(STAGES))}"
        )
    cls = STAGES[name]
    settings = from_table(cls.Settings, {k: v for k, v in table.items() if k != "stage"}, source, prefix)
    return cls(settings)


def pipeline_from_table(table: dict[str, Any], source: str) -> Pipeline:
    """The pipeline of a parsed policy file (its ``pipeline`` and ``pipeline_cloud`` keys)."""
    cloud = from_table(
        CloudSettings, table.get("pipeline_cloud", {"voxel_m": 0.005}), source, "pipeline_cloud."
    )
    if "pipeline" not in table:
        return Pipeline(tuple(STAGES[n]() for n in DEFAULT_STAGES), cloud)
    tables = table["pipeline"]
    if not isinstance(tables, list):
        raise ConfigError(source, "pipeline", "must be an array of tables ([[pipeline]])")
    stages = tuple(stage_from_table(t, source, i) for i, t in enumerate(tables))
    seen = [s.name for s in stages]
    for name in ("nms", "top_k"):
        if seen.count(name) > 1:
            raise ConfigError(
                source, f"pipeline[{len(seen) - 1 - seen[::-1].index(name)}].stage", f"{name!r} twice"
            )
    return Pipeline(stages, cloud)


def default_pipeline() -> Pipeline:
    """:data:`DEFAULT_STAGES` with every setting at its default."""
    return pipeline_from_table({}, "<default pipeline>")
