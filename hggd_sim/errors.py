"""One exception hierarchy for the whole project.

Every error a user can cause (a bad file, a bad config field, an impossible request)
derives from :class:`HggdSimError`, so a command-line run can report it in one line.
"""

from __future__ import annotations


class HggdSimError(Exception):
    """Base class of every error raised on purpose by hggd-sim."""


class MeshError(HggdSimError):
    """A mesh file or array that cannot be used; the message names the file and the problem."""

    def __init__(self, source: str, problem: str) -> None:
        self.source = source
        self.problem = problem
        super().__init__(f"{source}: {problem}")


class ConfigError(HggdSimError):
    """A bad task, policy or experiment spec; the message names the file and the field.

    It reads ``"SOURCE: field 'FIELD': PROBLEM"``; an empty ``field`` (the whole file is at
    fault: missing, not TOML) leaves out the field part, an empty ``source`` (a settings
    class validated before the file that holds it is known) the source part.
    """

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        where = f"{source}: " if source else ""
        what = f"field '{field}': " if field else ""
        super().__init__(f"{where}{what}{problem}")


class AssetError(HggdSimError):
    """A robot model or other asset that cannot be found."""


class SimulationError(HggdSimError):
    """The physics became invalid (NaN, instability)."""


class SceneError(HggdSimError):
    """No valid scene could be built for a seed (every candidate was rejected)."""
