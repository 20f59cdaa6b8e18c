"""What one grasp attempt did physically: the executor's record, before any judgement.

:class:`~hggd_sim.robot.execute.GraspExecutor` fills an :class:`AttemptMeasurement`; the
benchmark protocol (:mod:`hggd_sim.protocol.success`) classifies it into an outcome. The
record holds no thresholds of the success rule: only what was planned, touched, closed on,
lifted and held, and how long each part took.

An attempt stops at its first event, so the later fields keep their defaults:

- no grasp proposed (``proposed == 0``), or none planned (``plan_failure`` set): no physics;
- a robot-scene contact before closing (``contact`` set): the attempt stops there;
- no object between the fingers after closing (``closed_on_object`` False): no lift;
- the object fell out of the fingers during the hold (``fell_out``): the hold stops;
- a simulation failure (``sim_error`` set) at any point of the physics.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AttemptMeasurement:
    """The physical record of one attempt (SI units).

    Attributes:
        proposed: grasps in the ranked batch handed to the executor (0: nothing to do).
        grasp_index: index of the executed grasp in its batch (-1 if none or unknown).
        plan_failure: why no grasp was planned, in words ("" when one was).
        object_index: the object involved: the one between the fingers, the one struck, or
            the one nearest the grasp centre; -1 if the scene has none.
        contact: the first robot-scene contact before closing, as
            ``"<segment>: <robot geom> hit <scene geom>"`` ("" if none).
        closed_on_object: an object touched both distal finger links after closing.
        fell_out: during the hold, the object dropped out of the fingers (below
            ``ExecutionOptions.fallen_rise_m`` above its start and no longer between them).
        hold_ran_s: simulated time the hold ran, seconds: the full hold unless the object
            fell out first (0 when it was lost in the lift, or no lift ran).
        held_at_end: the object was between the fingers when the hold ended.
        rise_m: how far the involved object's centre rose from its start to the end of the
            attempt, metres (0 if no object, or not finite).
        left_table: objects on the table before the attempt and off it after (finite ones).
        sim_error: why the simulation became invalid (NaN, instability), "" if it did not.
        planning_s: wall time of grasp selection, IK and collision checks.
        execution_s: wall time of the physics.
        sim_time_s: simulated time of the attempt.
    """

    proposed: int
    grasp_index: int = -1
    plan_failure: str = ""
    object_index: int = -1
    contact: str = ""
    closed_on_object: bool = False
    fell_out: bool = False
    hold_ran_s: float = 0.0
    held_at_end: bool = False
    rise_m: float = 0.0
    left_table: tuple[int, ...] = ()
    sim_error: str = ""
    planning_s: float = 0.0
    execution_s: float = 0.0
    sim_time_s: float = 0.0

    def __post_init__(self) -> None:
        if self.proposed < 0:
            raise ValueError(f"AttemptMeasurement.proposed must be >= 0, got {self.proposed}")
        if self.hold_ran_s < 0:
            raise ValueError(f"AttemptMeasurement.hold_ran_s must be >= 0, got {self.hold_ran_s}")
        if self.held_at_end and (self.fell_out or not self.closed_on_object):
            raise ValueError(
                "AttemptMeasurement.held_at_end: an object held at the end was closed on and did not fall out"
            )

    @property
    def ran_physics(self) -> bool:
        """Whether the attempt reached the physics (a grasp was proposed and planned)."""
        return self.proposed > 0 and not self.plan_failure
