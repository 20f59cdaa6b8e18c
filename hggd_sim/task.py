"""Tasks: a scene recipe plus the episode rules, loaded from ``tasks/<name>.toml``."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from hggd_sim.config import from_table, read_toml, spec_path
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.grippers import DEFAULT_GRIPPER, gripper_by_name
from hggd_sim.paths import TASKS_DIR
from hggd_sim.protocol.success import SuccessRule
from hggd_sim.scene.recipe import SceneRecipe


@dataclass(frozen=True)
class EpisodeRules:
    """When a clutter-clearing episode stops (besides a cleared scene).

    Attributes:
        max_attempts: grasp attempts per episode (the seed paper uses 15).
        max_consecutive_failures: stop after this many failed attempts in a row; 0 turns
            the rule off (VGN uses 2).
        hold_s: how long a lifted object must stay in the grasp.
        lift_m: how far the object must rise above where it started; the planner lifts the
            grasp ``LIFT_MARGIN_M`` higher (:mod:`hggd_sim.protocol.success`).
    """

    max_attempts: int = 15
    max_consecutive_failures: int = 0
    hold_s: float = 1.0
    lift_m: float = 0.10

    def validate(self) -> None:
        if self.max_attempts < 1:
            raise ConfigError("", "max_attempts", f"must be at least 1, got {self.max_attempts}")
        if self.max_consecutive_failures < 0:
            raise ConfigError("", "max_consecutive_failures", "must be 0 (off) or positive")
        SuccessRule.from_episode(self)  # lift_m and hold_s: a rule the robot can execute


@dataclass(frozen=True)
class TaskSpec:
    """A named task.

    Attributes:
        name: the task name (``pile``, ``packed``, ...).
        description: one line for reports.
        scene: how scenes are built.
        episode: the episode rules.
        gripper: the gripper on the arm, a name in :data:`hggd_sim.grasp.grippers.GRIPPERS`;
            its model (:attr:`gripper_model`) is what every check and the executor use.
        source: the file it was loaded from.
    """

    name: str
    description: str = ""
    scene: SceneRecipe = field(default_factory=SceneRecipe)
    episode: EpisodeRules = field(default_factory=EpisodeRules)
    gripper: str = DEFAULT_GRIPPER
    source: str = ""

    def validate(self) -> None:
        gripper_by_name(self.gripper)

    @property
    def gripper_model(self) -> GripperModel:
        """The model of the task's gripper."""
        return gripper_by_name(self.gripper, self.source)

    def with_objects(self, objects: str) -> TaskSpec:
        """The same task with another object set (``--objects``)."""
        return replace(self, scene=replace(self.scene, objects=objects))


def available_tasks() -> list[str]:
    return sorted(p.stem for p in TASKS_DIR.glob("*.toml"))


def load_task(name_or_path: str | Path) -> TaskSpec:
    """Load ``tasks/<name>.toml`` or a TOML file path."""
    path = spec_path(name_or_path, TASKS_DIR, "task")
    table = read_toml(path)
    table.setdefault("name", path.stem)
    return replace(from_table(TaskSpec, table, str(path)), source=str(path))
