"""The stage interface: one job, one settings dataclass, one check its output passes.

A stage class has a ``name`` (what a policy's ``[[pipeline]]`` table names in ``stage``), a
frozen ``Settings`` dataclass (the table's other keys) and

* ``apply(cands, ctx) -> StageOutput``: the grasps it keeps (moved, re-scored or re-ordered
  as its job says) and the grasps it removed;
* ``check(cands, ctx) -> (N,) bool``: the property every grasp ``apply`` returns has.

A :class:`CheckStage` only removes: ``apply`` keeps what ``check`` passes. Stages that move
grasps (repair, centring, table clearance) keep them passing the pipeline's check stages
(:meth:`StageContext.passes`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.postprocess.candidates import Candidates, StageContext


@dataclass(frozen=True)
class StageOutput:
    """Attributes: kept, the grasps passed on; removed, the grasps dropped (world frame)."""

    kept: Candidates
    removed: Grasps


@dataclass(frozen=True)
class NoSettings:
    """A stage without settings."""


class Stage:
    """Base of every stage; subclasses set ``name`` and ``Settings`` and define ``apply``/``check``."""

    name: ClassVar[str] = ""
    Settings: ClassVar[type] = NoSettings

    def __init__(self, settings: Any = None) -> None:
        self.settings = settings if settings is not None else self.Settings()

    def apply(self, cands: Candidates, ctx: StageContext) -> StageOutput:
        raise NotImplementedError

    def check(self, cands: Candidates, ctx: StageContext) -> np.ndarray:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.settings})"


def split(cands: Candidates, keep: np.ndarray) -> StageOutput:
    """``cands[keep]`` kept, the others removed."""
    keep = np.asarray(keep, dtype=bool)
    return StageOutput(cands[keep], cands[~keep].grasps)


class CheckStage(Stage):
    """A stage that removes the grasps failing its :meth:`check` and changes nothing else."""

    def apply(self, cands: Candidates, ctx: StageContext) -> StageOutput:
        return split(cands, self.check(cands, ctx))
