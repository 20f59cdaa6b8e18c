"""An experiment: a grid of (task, policy) cells run with the same episodes, from a TOML file.

An experiment file::

    name = "compare"                    # optional, defaults to the file stem
    description = "one line for reports"
    tasks = ["pile", "packed"]          # task names (tasks/*.toml) or .toml paths
    policies = ["oracle", "antipodal"]  # policy names (policies/*.toml) or .toml paths
    objects = "ycb-test"                # optional: override every task's object set
    episodes = 30                       # episodes per cell
    seed = 0                            # run seed of every cell (0 is a seed like any other)

    [task_episodes]                     # optional: another episode count for some tasks
    packed = 150

    [only]                              # optional: a task that runs only some policies
    "tasks/pile-noisy.toml" = ["hggd", "policies/ablation/hggd-no-fusion.toml"]

Every cell uses the run seed ``seed``, so episode ``i`` has the same seed, and hence the same
scene, in every cell of a task.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from hggd_sim.config import from_table, read_toml
from hggd_sim.errors import ConfigError


@dataclass(frozen=True)
class ExperimentSpec:
    """A loaded experiment.

    Attributes:
        name: the experiment name.
        description: one line for reports.
        tasks: task names or ``.toml`` paths, in order.
        policies: policy names or ``.toml`` paths, in order.
        objects: object-set override for every task ("" keeps each task's own set).
        episodes: episodes per (task, policy) cell, at least 1.
        seed: run seed of every cell, a non-negative int.
        source: the file it was loaded from ("" when built in code).
        only: task entry -> the policy entries run on it; a task not named runs every
            policy. Keys and values are spelled as in ``tasks`` and ``policies``.
        task_episodes: task entry -> episodes per cell of that task, instead of
            ``episodes`` (a task whose rates vary less needs fewer for the same interval).
    """

    name: str = ""
    description: str = ""
    tasks: tuple[str, ...] = ()
    policies: tuple[str, ...] = ()
    objects: str = ""
    episodes: int = 30
    seed: int = 0
    source: str = ""
    only: dict = field(default_factory=dict)
    task_episodes: dict = field(default_factory=dict)

    def validate(self) -> None:
        for name in ("tasks", "policies"):
            values = getattr(self, name)
            if not values:
                raise ConfigError(self.source, name, "must name at least one entry")
            if any(not v for v in values):
                raise ConfigError(self.source, name, "entries must be non-empty strings")
            duplicates = sorted({v for v in values if values.count(v) > 1})
            if duplicates:
                raise ConfigError(self.source, name, f"repeats {', '.join(duplicates)}")
        if self.episodes < 1:
            raise ConfigError(self.source, "episodes", f"must be at least 1, got {self.episodes}")
        if self.seed < 0:
            raise ConfigError(self.source, "seed", f"must be a non-negative int, got {self.seed}")
        for task, policies in self.only.items():
            where = f"only.{task}"
            if task not in self.tasks:
                raise ConfigError(self.source, where, f"'{task}' is not one of the tasks")
            if not isinstance(policies, (list, tuple)) or not policies:
                raise ConfigError(self.source, where, "must be a non-empty array of policy entries")
            unknown = [p for p in policies if p not in self.policies]
            if unknown:
                raise ConfigError(self.source, where, f"'{unknown[0]}' is not one of the policies")

        for task, n in self.task_episodes.items():
            where = f"task_episodes.{task}"
            if task not in self.tasks:
                raise ConfigError(self.source, where, f"'{task}' is not one of the tasks")
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise ConfigError(self.source, where, f"must be an int of at least 1, got {n!r}")

    def episodes_for(self, task: str) -> int:
        """Episodes per cell of the task entry ``task``."""
        return self.task_episodes.get(task, self.episodes)

    def runs(self, task: str, policy: str) -> bool:
        """Whether the cell (task entry, policy entry) is part of the experiment."""
        return task not in self.only or policy in self.only[task]

    def with_overrides(
        self,
        tasks: tuple[str, ...] | None = None,
        policies: tuple[str, ...] | None = None,
        objects: str | None = None,
        episodes: int | None = None,
    ) -> ExperimentSpec:
        """The same experiment with command-line overrides applied (None keeps a field), validated.
        ``episodes`` applies to every task, ``task_episodes`` included."""
        changes = {
            k: v
            for k, v in {
                "tasks": tasks,
                "policies": policies,
                "objects": objects,
                "episodes": episodes,
            }.items()
            if v is not None
        }
        spec = replace(self, **changes)
        # Restrictions of tasks and policies left out by the overrides no longer apply.
        only = {
            t: tuple(p for p in ps if p in spec.policies) for t, ps in self.only.items() if t in spec.tasks
        }
        task_episodes = {} if episodes is not None else self.task_episodes
        spec = replace(
            spec,
            only={t: ps for t, ps in only.items() if ps},
            task_episodes={t: n for t, n in task_episodes.items() if t in spec.tasks},
        )
        spec.validate()
        return spec


def load_experiment(path: str | Path) -> ExperimentSpec:
    """Load an experiment TOML file; a bad field raises ConfigError naming the file and field."""
    path = Path(path)
    table = read_toml(path)
    if "source" in table:
        raise ConfigError(str(path), "source", "unknown field")
    table.setdefault("name", path.stem)
    table["source"] = str(path)
    return from_table(ExperimentSpec, table, str(path))
