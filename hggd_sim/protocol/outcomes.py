"""The outcome taxonomy of one grasp attempt.

Every attempt row of a run (``attempts.jsonl``) carries exactly one :class:`Outcome`. The
values are the strings written to disk; never rename one without migrating old runs. Which
outcome a measured attempt gets is the success rule's (:mod:`hggd_sim.protocol.success`).
"""

from __future__ import annotations

from enum import Enum


class Outcome(str, Enum):
    """What happened on one attempt. The value is the on-disk string."""

    SUCCESS = "success"
    NO_GRASP = "no_grasp"
    UNREACHABLE = "unreachable"
    COLLISION = "collision"
    EMPTY = "empty"
    SLIPPED = "slipped"
    SIM_ERROR = "sim_error"

    @property
    def description(self) -> str:
        """One line saying what the outcome means."""
        return _DESCRIPTIONS[self]

    @property
    def is_executed_attempt(self) -> bool:
        """Whether the attempt counts in the grasp success rate's denominator.

        ``no_grasp`` (the policy proposed nothing) and ``sim_error`` (the simulator failed,
        not the policy) are not grasp attempts; every other outcome is, ``unreachable``
        included: the policy chose a grasp the robot could not reach.
        """
        return self not in (Outcome.NO_GRASP, Outcome.SIM_ERROR)

    @classmethod
    def parse(cls, value: str) -> Outcome:
        """The outcome named by ``value``; a ValueError lists the valid names."""
        try:
            return cls(value)
        except ValueError:
            valid = ", ".join(o.value for o in cls)
            raise ValueError(f"unknown outcome {value!r}; valid outcomes: {valid}") from None


_DESCRIPTIONS: dict[Outcome, str] = {
    Outcome.SUCCESS: "the object was grasped, lifted and held, then removed from the scene",
    Outcome.NO_GRASP: "the policy proposed no grasp, so nothing was attempted",
    Outcome.UNREACHABLE: "no collision-free arm motion reaches the chosen grasp",
    Outcome.COLLISION: "the arm or gripper struck the scene before the fingers closed",
    Outcome.EMPTY: "the fingers closed on nothing",
    Outcome.SLIPPED: "the object was held at closing but lost during the lift or the hold",
    Outcome.SIM_ERROR: "the simulation became invalid (NaN or instability); the episode ends",
}
