"""The grippers a task can name: :data:`GRIPPERS` and :func:`gripper_by_name`.

A task's ``gripper`` field (:class:`hggd_sim.task.TaskSpec`) is a key of :data:`GRIPPERS`;
the entry points (the episode stepper, the CLI) look the model up here once and pass it down.
Adding a gripper is its module (a :class:`~hggd_sim.grasp.gripper.GripperModel` like
:mod:`hggd_sim.grasp.robotiq_2f85`), its measurement test and one line here.
"""

from __future__ import annotations

from hggd_sim.errors import ConfigError
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.robotiq_2f85 import ROBOTIQ_2F85

#: The gripper a task uses when it names none.
DEFAULT_GRIPPER = "robotiq_2f85"

#: Every gripper model by the name a task gives it.
GRIPPERS: dict[str, GripperModel] = {
    "robotiq_2f85": ROBOTIQ_2F85,
}


def default_gripper() -> GripperModel:
    """The model of :data:`DEFAULT_GRIPPER`, for code that builds a robot when no task names one."""
    return GRIPPERS[DEFAULT_GRIPPER]


def gripper_by_name(name: str, where: str = "") -> GripperModel:
    """The registered gripper model called ``name``.

    Args:
        name: a key of :data:`GRIPPERS`.
        where: the file the name came from, for the error ("" where the caller adds it).

    Raises:
        ConfigError: naming ``where``'s ``gripper`` field and the known names, when
            ``name`` is not registered.
    """
    model = GRIPPERS.get(name) if isinstance(name, str) else None
    if model is None:
        raise ConfigError(where, "gripper", f"unknown gripper {name!r}; known: {', '.join(sorted(GRIPPERS))}")
    return model
