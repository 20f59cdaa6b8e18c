"""The on-disk rows of a run: one :class:`AttemptRecord` per attempt, one :class:`EpisodeRecord`
per finished episode.

Each record is a frozen dataclass with ``to_dict``/``from_dict`` (a JSON-ready mapping) and
``to_json``/``from_json`` (one line of ``attempts.jsonl`` or ``episodes.jsonl``, without the
newline). Field names are the JSON keys. Floats round-trip exactly; NaN and infinity are
refused, so every file is standard JSON.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, fields
from enum import Enum
from typing import Any

import numpy as np

from hggd_sim.errors import HggdSimError
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.protocol.outcomes import Outcome


class RecordError(HggdSimError):
    """A record that cannot be built or read; the message names the source and the field."""


class EndReason(str, Enum):
    """Why an episode stopped. The value is the on-disk string."""

    CLEARED = "cleared"
    #: The table is empty, but some objects left it other than by grasping: not cleared.
    EMPTIED = "emptied"
    NO_GRASP = "no_grasp"
    MAX_ATTEMPTS = "max_attempts"
    CONSECUTIVE_FAILURES = "consecutive_failures"
    SIM_ERROR = "sim_error"


@dataclass(frozen=True)
class ChosenGrasp:
    """The grasp an attempt executed.

    Attributes:
        T_world_grasp: 4x4 pose as nested tuples of floats (grasp frame in the world frame).
        width_m: jaw opening in metres.
        score: the policy's score.
    """

    T_world_grasp: tuple[tuple[float, ...], ...]
    width_m: float
    score: float

    def __post_init__(self) -> None:
        T = np.asarray(self.T_world_grasp, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise RecordError(f"grasp: T_world_grasp must be a finite 4x4, got shape {T.shape}")
        object.__setattr__(self, "T_world_grasp", tuple(tuple(float(v) for v in r) for r in T))
        object.__setattr__(self, "width_m", _finite("grasp.width_m", self.width_m))
        object.__setattr__(self, "score", _finite("grasp.score", self.score))

    @staticmethod
    def from_grasps(grasps: Grasps, index: int) -> ChosenGrasp:
        """Grasp ``index`` of a batch."""
        return ChosenGrasp(
            grasps.T_world_grasp[index], float(grasps.width_m[index]), float(grasps.score[index])
        )

    @property
    def T(self) -> np.ndarray:
        """(4, 4) float64 T_world_grasp."""
        return np.array(self.T_world_grasp, dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return {
            "T_world_grasp": [list(r) for r in self.T_world_grasp],
            "width_m": self.width_m,
            "score": self.score,
        }

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> ChosenGrasp:
        _check_keys("grasp", data, fields(ChosenGrasp))
        return ChosenGrasp(data["T_world_grasp"], data["width_m"], data["score"])


@dataclass(frozen=True)
class AttemptRecord:
    """One row of ``attempts.jsonl``.

    Attributes:
        episode: episode index within the run (0-based).
        episode_seed: the episode's seed (see ``store.episode_seed``).
        attempt: attempt index within the episode (0-based).
        grasp: the executed grasp; None exactly when the outcome is ``no_grasp`` (or may be
            None for ``sim_error``, which can happen before a grasp is chosen).
        outcome: what happened.
        object_index: index of the object grasped or targeted (None if none).
        object_name: that object's name (None exactly when object_index is None).
        knocked_off: names of objects that left the workspace during the attempt (events).
        perception_s: wall seconds of rendering + detection.
        planning_s: wall seconds of motion planning; None when no planning ran.
        execution_s: wall seconds of simulated execution; None when nothing was executed.
        detail: why, in words: the failed IK waypoint, the contact pair of a collision, ...
    """

    episode: int
    episode_seed: int
    attempt: int
    grasp: ChosenGrasp | None
    outcome: Outcome
    object_index: int | None
    object_name: str | None
    knocked_off: tuple[str, ...]
    perception_s: float
    planning_s: float | None
    execution_s: float | None
    detail: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "detail", str(self.detail))
        for name in ("episode", "episode_seed", "attempt"):
            object.__setattr__(self, name, _nonneg_int(name, getattr(self, name)))
        try:
            object.__setattr__(self, "outcome", Outcome.parse(self.outcome))
        except ValueError as e:
            raise RecordError(f"attempt: field 'outcome': {e}") from None
        if self.grasp is not None and not isinstance(self.grasp, ChosenGrasp):
            raise RecordError("attempt: field 'grasp' must be a ChosenGrasp or None")
        if self.outcome is Outcome.NO_GRASP and self.grasp is not None:
            raise RecordError("attempt: a 'no_grasp' attempt cannot have a grasp")
        if self.outcome not in (Outcome.NO_GRASP, Outcome.SIM_ERROR) and self.grasp is None:
            raise RecordError(f"attempt: a '{self.outcome.value}' attempt needs its grasp")
        if (self.object_index is None) != (self.object_name is None):
            raise RecordError("attempt: object_index and object_name must both be set or null")
        if self.object_index is not None:
            object.__setattr__(self, "object_index", _nonneg_int("object_index", self.object_index))
            object.__setattr__(self, "object_name", str(self.object_name))
        if isinstance(self.knocked_off, str):
            raise RecordError("attempt: field 'knocked_off' must be a list of names")
        object.__setattr__(self, "knocked_off", tuple(str(n) for n in self.knocked_off))
        object.__setattr__(self, "perception_s", _seconds("perception_s", self.perception_s))
        for name in ("planning_s", "execution_s"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _seconds(name, value))

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["grasp"] = None if self.grasp is None else self.grasp.to_dict()
        out["outcome"] = self.outcome.value
        out["knocked_off"] = list(self.knocked_off)
        return out

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> AttemptRecord:
        _check_keys("attempt", data, fields(AttemptRecord))
        values = dict(data)
        try:
            if values["grasp"] is not None:
                values["grasp"] = ChosenGrasp.from_dict(values["grasp"])
            return AttemptRecord(**values)
        except (TypeError, ValueError) as e:
            raise RecordError(f"attempt: {e}") from None

    def to_json(self) -> str:
        return _dumps(self.to_dict())

    @staticmethod
    def from_json(line: str) -> AttemptRecord:
        return AttemptRecord.from_dict(_loads("attempt", line))


@dataclass(frozen=True)
class EpisodeRecord:
    """One row of ``episodes.jsonl``, written when an episode ends.

    Attributes:
        episode: episode index within the run (0-based).
        episode_seed: the episode's seed.
        task: task name.
        policy: policy (detector) name.
        num_objects: objects in the scene after building and settling.
        objects_removed: objects removed by grasping (knocked-off objects are not removed).
        attempts: number of attempt rows the episode wrote (``no_grasp`` rows included).
        cleared: whether the scene was fully cleared (true exactly when end_reason is cleared).
        end_reason: why the episode stopped.
        knocked_off: number of objects that left the workspace other than by grasping.
        wall_s: wall seconds of the whole episode.
    """

    episode: int
    episode_seed: int
    task: str
    policy: str
    num_objects: int
    objects_removed: int
    attempts: int
    cleared: bool
    end_reason: EndReason
    knocked_off: int
    wall_s: float

    def __post_init__(self) -> None:
        ints = ("episode", "episode_seed", "num_objects", "objects_removed", "attempts")
        for name in (*ints, "knocked_off"):
            object.__setattr__(self, name, _nonneg_int(name, getattr(self, name)))
        if not isinstance(self.cleared, (bool, np.bool_)):
            raise RecordError(f"episode: field 'cleared' must be a bool, got {self.cleared!r}")
        object.__setattr__(self, "cleared", bool(self.cleared))
        object.__setattr__(self, "task", str(self.task))
        object.__setattr__(self, "policy", str(self.policy))
        try:
            object.__setattr__(self, "end_reason", EndReason(self.end_reason))
        except ValueError:
            valid = ", ".join(r.value for r in EndReason)
            raise RecordError(
                f"episode: field 'end_reason': unknown {self.end_reason!r}; valid: {valid}"
            ) from None
        if self.cleared != (self.end_reason is EndReason.CLEARED):
            raise RecordError("episode: 'cleared' must be true exactly when end_reason is cleared")
        if self.objects_removed + self.knocked_off > self.num_objects:
            raise RecordError(
                f"episode: objects_removed ({self.objects_removed}) + knocked_off "
                f"({self.knocked_off}) exceeds num_objects ({self.num_objects})"
            )
        object.__setattr__(self, "wall_s", _seconds("wall_s", self.wall_s))

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["end_reason"] = self.end_reason.value
        return out

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> EpisodeRecord:
        _check_keys("episode", data, fields(EpisodeRecord))
        try:
            return EpisodeRecord(**data)
        except (TypeError, ValueError) as e:
            raise RecordError(f"episode: {e}") from None

    def to_json(self) -> str:
        return _dumps(self.to_dict())

    @staticmethod
    def from_json(line: str) -> EpisodeRecord:
        return EpisodeRecord.from_dict(_loads("episode", line))


def _dumps(data: Mapping[str, Any]) -> str:
    return json.dumps(data, allow_nan=False, separators=(",", ":"))


def _loads(kind: str, line: str) -> Mapping[str, Any]:
    try:
        data = json.loads(line)
    except json.JSONDecodeError as e:
        raise RecordError(f"{kind}: not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise RecordError(f"{kind}: expected a JSON object, got {type(data).__name__}")
    return data


def _check_keys(kind: str, data: Mapping[str, Any], expected) -> None:
    """Every field without a default must be present, and no other key."""
    required = {f.name for f in expected if f.default is MISSING and f.default_factory is MISSING}
    missing = sorted(required - set(data))
    unknown = sorted(set(data) - {f.name for f in expected})
    if missing or unknown:
        raise RecordError(f"{kind}: missing fields {missing}, unknown fields {unknown}")


def _nonneg_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise RecordError(f"field '{name}' must be a non-negative int, got {value!r}")
    return int(value)


def _finite(name: str, value: Any) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise RecordError(f"field '{name}' must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise RecordError(f"field '{name}' must be finite, got {out}")
    return out


def _seconds(name: str, value: Any) -> float:
    out = _finite(name, value)
    if out < 0:
        raise RecordError(f"field '{name}' must be >= 0 seconds, got {out}")
    return out
