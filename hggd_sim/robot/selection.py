"""Choose the grasp to execute from a ranked batch: the first one the robot can carry out.

A grasp passes when IK converges (1 mm / 1 degree) at every waypoint of its motion and the
planned path is free of robot-scene contacts in the kinematic check
(:meth:`hggd_sim.robot.execute.GraspExecutor.plan`). Grasps are tried in rank order and
the search stops at the first that passes, so a good detector costs one plan per attempt.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.robot.planning import GraspPlan

if TYPE_CHECKING:
    from hggd_sim.robot.execute import GraspExecutor


@dataclass(frozen=True)
class GraspSelection:
    """The first grasp of a ranked batch that can be executed.

    Attributes:
        index: its index in the batch, -1 if none passed.
        plan: its plan, None if none passed.
        tried: how many grasps were planned.
        reasons: why each rejected grasp failed, in rank order (``tried - 1`` entries when
            one passed, ``tried`` when none did).
        planning_s: wall time of the selection.
    """

    index: int
    plan: GraspPlan | None
    tried: int
    reasons: tuple[str, ...]
    planning_s: float


def select_grasp(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    grasps: Grasps,
    executor: GraspExecutor | None = None,
    max_candidates: int | None = None,
) -> GraspSelection:
    """The first grasp of ``grasps`` (ranked best first) whose IK converges and whose path
    is collision-free, planned from the current state of ``data`` (which is not changed).

    Args:
        model, data: the live scene.
        grasps: the ranked batch (N may be 0).
        executor: a :class:`GraspExecutor` built for ``model``; building one costs about
            0.1 s, so pass it when selecting repeatedly.
        max_candidates: try at most this many grasps (all when None).
    """
    from hggd_sim.robot.execute import executor_for

    executor = executor_for(model, executor)
    start = time.perf_counter()
    reasons: list[str] = []
    n = len(grasps) if max_candidates is None else min(len(grasps), max_candidates)
    for i in range(n):
        result = executor.plan(data, grasps.T_world_grasp[i], float(grasps.width_m[i]))
        if result.plan is not None:
            return GraspSelection(i, result.plan, i + 1, tuple(reasons), _since(start))
        reasons.append(result.reason)
    return GraspSelection(-1, None, n, tuple(reasons), _since(start))


def _since(start: float) -> float:
    return time.perf_counter() - start
