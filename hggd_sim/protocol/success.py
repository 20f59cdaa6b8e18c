"""The success rule of the benchmark, and the outcome of every grasp attempt.

The executor (:mod:`hggd_sim.robot.execute`) measures what an attempt did
(:class:`~hggd_sim.robot.measurement.AttemptMeasurement`); :meth:`SuccessRule.classify`
judges it into exactly one :class:`~hggd_sim.protocol.outcomes.Outcome`, first match wins:

- ``no_grasp``: the policy proposed nothing;
- ``sim_error``: the simulation became invalid;
- ``unreachable``: no proposed grasp had a converged IK and a collision-free path;
- ``collision``: the robot touched the scene before closing;
- ``empty``: no object between the fingers after closing;
- ``slipped``: the object fell out of the fingers during the lift or the hold, or it ended
  the hold lower than ``rise_m`` above its start or no longer between the fingers;
- ``success``: the object rose at least ``rise_m``, the hold ran ``hold_s`` and the object
  was still between the fingers at its end.

The task's episode settings give the rule (``episode.lift_m`` is ``rise_m``,
``episode.hold_s`` is ``hold_s``), and the rule gives the executor's motion
(:func:`execution_options`): the planner lifts ``rise_m + LIFT_MARGIN_M``, since an object
slides a few millimetres in the grip while lifting, and the hold stops early once the
object is below ``FALLEN_FRACTION * rise_m`` and out of the fingers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from hggd_sim.errors import ConfigError
from hggd_sim.protocol.outcomes import Outcome
from hggd_sim.robot.execute import ExecutionOptions
from hggd_sim.robot.measurement import AttemptMeasurement
from hggd_sim.robot.planning import MAX_LIFT_M

if TYPE_CHECKING:
    from hggd_sim.task import EpisodeRules

#: How much higher than the success rise the planner lifts the grasp, metres.
LIFT_MARGIN_M = 0.03

#: Below this fraction of the success rise, an object out of the fingers has fallen.
FALLEN_FRACTION = 0.5

#: Slack on the hold time, seconds (the hold runs a whole number of physics steps).
_HOLD_SLACK_S = 1e-9

#: The task field of each rule field, for errors raised while loading a task.
_TASK_FIELD = {"rise_m": "lift_m", "hold_s": "hold_s"}


@dataclass(frozen=True)
class Verdict:
    """The outcome of one attempt and why, in words (empty for a success)."""

    outcome: Outcome
    detail: str = ""


@dataclass(frozen=True)
class SuccessRule:
    """When a grasp counts as a success (SI units).

    Attributes:
        rise_m: how far the object must rise above where it started.
        hold_s: how long it must then stay between the fingers.
    """

    rise_m: float = 0.10
    hold_s: float = 1.0

    def __post_init__(self) -> None:
        if not self.rise_m > 0:
            raise ConfigError("SuccessRule", "rise_m", f"must be > 0, got {self.rise_m}")
        if not self.hold_s >= 0:
            raise ConfigError("SuccessRule", "hold_s", f"must be >= 0, got {self.hold_s}")
        if self.lift_m > MAX_LIFT_M:
            raise ConfigError(
                "SuccessRule",
                "rise_m",
                f"a rise of {self.rise_m} m needs a lift of {self.lift_m:.3f} m (LIFT_MARGIN_M = "
                f"{LIFT_MARGIN_M} m more), above the planner's MAX_LIFT_M = {MAX_LIFT_M} m: "
                "the arm cannot lift a grasp that far even at the middle of the table",
            )

    @classmethod
    def from_episode(cls, rules: EpisodeRules) -> SuccessRule:
        """The rule of a task's episode settings; errors name the task's fields."""
        try:
            return cls(rise_m=rules.lift_m, hold_s=rules.hold_s)
        except ConfigError as exc:
            raise ConfigError("", _TASK_FIELD[exc.field], exc.problem) from None

    @property
    def lift_m(self) -> float:
        """The planner's lift height above the grasp, metres."""
        return self.rise_m + LIFT_MARGIN_M

    def classify(self, m: AttemptMeasurement) -> Verdict:
        """The outcome of the attempt ``m`` measured (first match of the module's list)."""
        if m.proposed == 0:
            return Verdict(Outcome.NO_GRASP, "no grasps")
        if m.sim_error:
            return Verdict(Outcome.SIM_ERROR, m.sim_error)
        if m.plan_failure:
            return Verdict(Outcome.UNREACHABLE, m.plan_failure)
        if m.contact:
            return Verdict(Outcome.COLLISION, m.contact)
        if not m.closed_on_object:
            return Verdict(Outcome.EMPTY, "no object between the fingers")
        if m.fell_out:
            when = f"after {m.hold_ran_s:.2f} s of the hold" if m.hold_ran_s > 0 else "in the lift"
            return Verdict(Outcome.SLIPPED, f"lost {when}")
        if m.hold_ran_s < self.hold_s - _HOLD_SLACK_S:
            return Verdict(Outcome.SLIPPED, f"held {m.hold_ran_s:.2f} s of a {self.hold_s:.2f} s hold")
        if m.held_at_end and m.rise_m >= self.rise_m:
            return Verdict(Outcome.SUCCESS)
        return Verdict(
            Outcome.SLIPPED, f"rose {1000 * m.rise_m:.0f} mm, between the fingers: {m.held_at_end}"
        )


def execution_options(rule: SuccessRule, base: ExecutionOptions | None = None) -> ExecutionOptions:
    """``base`` (default :class:`ExecutionOptions`) with the lift, hold and fall threshold of ``rule``."""
    base = base or ExecutionOptions()
    return replace(
        base,
        planning=replace(base.planning, lift_m=rule.lift_m),
        hold_s=rule.hold_s,
        fallen_rise_m=FALLEN_FRACTION * rule.rise_m,
    )
