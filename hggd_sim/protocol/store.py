"""The run directory of ``hggd-sim run --out DIR``, its resume semantics and episode seeds.

Layout:
    config.json       the resolved task, policy and seed, and the package versions
                      (:class:`RunConfig`);
    attempts.jsonl    one :class:`AttemptRecord` per line, append-only;
    episodes.jsonl    one :class:`EpisodeRecord` per line, append-only;
    summary.json      the :class:`Summary` of the finished episodes, rewritten atomically;
    recordings/       ``episode_XXXX.rrd`` when recording.

Every row is flushed and fsynced when written. An episode is finished exactly when its row is
in ``episodes.jsonl``. Opening a directory that already holds a run resumes it: the config
must match, a truncated last line (a killed write) is dropped, attempt rows of unfinished
episodes are dropped (both files are rewritten atomically when anything is dropped), and
:meth:`RunStore.remaining` says which episodes are left to run.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, TypeVar

import numpy as np

from hggd_sim.atomic import TMP_SUFFIX, atomic_write_bytes, atomic_write_text
from hggd_sim.config import differing_fields, lookup_dotted
from hggd_sim.errors import ConfigError, HggdSimError
from hggd_sim.machine import code_revision, cpu_name
from hggd_sim.protocol.metrics import Summary, check_consistent, summarize
from hggd_sim.protocol.records import AttemptRecord, EpisodeRecord, RecordError

CONFIG_FILE = "config.json"
ATTEMPTS_FILE = "attempts.jsonl"
EPISODES_FILE = "episodes.jsonl"
SUMMARY_FILE = "summary.json"
RECORDINGS_DIR = "recordings"

_R = TypeVar("_R", AttemptRecord, EpisodeRecord)

#: Version of the episode rules, stored in every run's config so that runs made under
#: different rules never resume into one another. 1: knocked-off objects were found only
#: during an attempt (runs without the field). 2: objects that leave the table while the arm
#: returns home are knocked off by that attempt too.
PROTOCOL_VERSION = 2
#: The version of a config.json written before the field existed.
UNVERSIONED_PROTOCOL = 1
#: The earlier value of a field that runs were once made without and whose value then is not
#: known: a stored config that lacks the field is compared without it.
UNRECORDED = "<unrecorded>"
#: The store's own fields added to config.json after runs had been made without them, each
#: with the value such a run had. Runs made before the environment was recorded resume with
#: any versions: which ones made them is not known. The settings' own such fields come with
#: the config (:attr:`RunConfig.earlier_values`), from the code that makes the settings.
STORE_EARLIER_VALUES = {
    "environment": UNRECORDED,
    "environment.compute": UNRECORDED,
    "environment.cpu": UNRECORDED,
    "environment.hggd_sim": UNRECORDED,
}
#: Recorded for the reader, not compared on resume: the same settings and package versions
#: on another machine of the same compute (``environment.compute``), or with a later commit
#: that changes no setting, may finish a run.
INFORMATIONAL_FIELDS = ("environment.cpu", "environment.hggd_sim")
#: The packages whose versions decide a run's numbers, recorded in its config.json
#: (``environment``); constraints.txt pins the versions the committed results were made with.
ENVIRONMENT_PACKAGES = ("mujoco", "mink", "numpy", "scipy", "torch")


def current_environment(torch_threads: int = 0, compute: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """What a run records as its ``environment``: the versions of python and of
    :data:`ENVIRONMENT_PACKAGES` (read from the installed metadata, so nothing is imported;
    a package that is not installed is left out), ``torch_threads``, the intra-op threads
    torch runs the policy with (0: the policy does not use torch), ``compute``, what the
    policy's device, precision and runtime resolved to where it has them, and ``cpu``, the
    machine's CPU (:func:`hggd_sim.machine.cpu_name`), and ``hggd_sim``, the code's version
    and commit (:func:`hggd_sim.machine.code_revision`); these two are not compared on resume.

    Both decide the numbers: mujoco 4.1.0 gives other results than 4.0.1, and HGGD's results
    change with torch's thread count (the order of float reductions changes).
    """
    env: dict[str, Any] = {"python": platform.python_version()}
    for name in ENVIRONMENT_PACKAGES:
        try:
            env[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    if isinstance(torch_threads, bool) or not isinstance(torch_threads, int) or torch_threads < 0:
        raise ValueError(f"torch_threads must be a non-negative int, got {torch_threads!r}")
    env["torch_threads"] = torch_threads
    if compute:
        env["compute"] = dict(compute)
    env["cpu"] = cpu_name()
    env["hggd_sim"] = code_revision()
    return env


def episode_seed(run_seed: int, index: int) -> int:
    """The seed of episode ``index`` of a run: a 63-bit int from ``SeedSequence``.

    ``SeedSequence(entropy=run_seed, spawn_key=(index,))`` is child ``index`` of
    ``SeedSequence(run_seed).spawn(...)``. ``run_seed = 0`` is a seed like any other.
    """
    _check_seed("run_seed", run_seed)
    _check_seed("index", index)
    ss = np.random.SeedSequence(entropy=int(run_seed), spawn_key=(int(index),))
    return int(ss.generate_state(1, dtype=np.uint64)[0]) >> 1


def episode_rng(run_seed: int, index: int) -> np.random.Generator:
    """The episode's generator, ``default_rng(episode_seed(run_seed, index))``.

    Built from the int seed, so the ``episode_seed`` written in a record alone reproduces it.
    """
    return np.random.default_rng(episode_seed(run_seed, index))


class RunDirectoryError(HggdSimError):
    """A directory that cannot hold or resume a run; the message names it."""


class RunConfigMismatch(ConfigError):
    """Resuming into a run directory whose config.json differs; ``field`` names the first
    differing field (dotted for nested settings)."""


@dataclass(frozen=True)
class RunConfig:
    """The resolved configuration of a run, written to ``config.json``.

    Attributes:
        task: task name.
        policy: policy (detector) name.
        seed: run seed, a non-negative int (0 is a seed like any other).
        task_settings: the resolved task settings, JSON-able (normalised through JSON).
        policy_settings: the resolved policy settings, JSON-able.
        protocol: the version of the episode rules (:data:`PROTOCOL_VERSION`).
        environment: the package versions and torch threads (:func:`current_environment`);
            empty when not recorded (configs written before the field; left out of
            :meth:`to_dict` then).
        earlier_values: dotted fields of the settings (``task_settings.*``,
            ``policy_settings.*``) added after runs had been made without them, each with
            the value such a run had (:data:`UNRECORDED`: compared without it), so that such
            a run resumes as it always did and a request for the new behaviour is refused.
            Given by the code that makes the settings (:func:`hggd_sim.protocol.run.run_config`);
            not written to config.json and not compared.
    Keep the number of episodes out of the settings so that a run can be extended.
    """

    task: str
    policy: str
    seed: int
    task_settings: Mapping[str, Any] = field(default_factory=dict)
    policy_settings: Mapping[str, Any] = field(default_factory=dict)
    protocol: int = PROTOCOL_VERSION
    environment: Mapping[str, Any] = field(default_factory=dict)
    earlier_values: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("task", "policy"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ConfigError("run config", name, "must be a non-empty string")
        try:
            _check_seed("seed", self.seed)
        except ValueError as e:
            raise ConfigError("run config", "seed", str(e)) from None
        object.__setattr__(self, "seed", int(self.seed))
        for name in ("task_settings", "policy_settings", "environment"):
            try:
                normalised = json.loads(json.dumps(getattr(self, name), allow_nan=False))
            except (TypeError, ValueError) as e:
                raise ConfigError("run config", name, f"must be JSON-able: {e}") from None
            if not isinstance(normalised, dict):
                raise ConfigError("run config", name, "must be a mapping")
            object.__setattr__(self, name, normalised)
        if isinstance(self.protocol, bool) or not isinstance(self.protocol, int) or self.protocol < 1:
            raise ConfigError("run config", "protocol", f"must be a positive int, got {self.protocol!r}")
        for dotted in self.earlier_values:
            if not isinstance(dotted, str) or dotted.split(".")[0] not in (
                "task_settings",
                "policy_settings",
            ):
                raise ConfigError(
                    "run config",
                    "earlier_values",
                    f"keys must be dotted fields under task_settings or policy_settings, got {dotted!r}",
                )
        object.__setattr__(self, "earlier_values", dict(self.earlier_values))

    def to_dict(self) -> dict[str, Any]:
        out = {
            "task": self.task,
            "policy": self.policy,
            "seed": self.seed,
            "task_settings": dict(self.task_settings),
            "policy_settings": dict(self.policy_settings),
            "protocol": self.protocol,
        }
        if self.environment:
            out["environment"] = dict(self.environment)
        return out

    @staticmethod
    def from_dict(data: Mapping[str, Any], source: str = "run config") -> RunConfig:
        """The config of a config.json; ``protocol`` and ``environment`` may be missing (a
        file written before they were recorded: version 1, environment unrecorded)."""
        expected = {"task", "policy", "seed", "task_settings", "policy_settings", "protocol", "environment"}
        data = {"protocol": UNVERSIONED_PROTOCOL, "environment": {}, **data}
        missing, unknown = sorted(expected - set(data)), sorted(set(data) - expected)
        if missing:
            raise ConfigError(source, missing[0], "missing")
        if unknown:
            raise ConfigError(source, unknown[0], "unknown field")
        return RunConfig(**data)


@dataclass(frozen=True)
class Recovery:
    """What opening a run directory found and repaired.

    Attributes:
        resumed: whether the directory already held a run.
        finished: sorted indices of the episodes with a row in episodes.jsonl.
        dropped_attempt_rows: attempt rows of unfinished episodes that were removed.
        dropped_partial_lines: truncated or unreadable last lines removed (both files).
    """

    resumed: bool
    finished: tuple[int, ...]
    dropped_attempt_rows: int
    dropped_partial_lines: int


class RunStore:
    """An open run directory. Use :meth:`open`; close it (or use ``with``) when done."""

    def __init__(
        self,
        root: Path,
        config: RunConfig,
        attempts: list[AttemptRecord],
        episodes: list[EpisodeRecord],
        recovery: Recovery,
    ) -> None:
        self.root = root
        self.config = config
        self.recovery = recovery
        self._attempts = attempts
        self._episodes = episodes
        self._finished = {e.episode for e in episodes}
        self._rows_per_episode: dict[int, int] = {}
        for a in attempts:
            self._rows_per_episode[a.episode] = self._rows_per_episode.get(a.episode, 0) + 1
        self._attempt_file: IO[bytes] | None = open(root / ATTEMPTS_FILE, "ab")
        self._episode_file: IO[bytes] | None = open(root / EPISODES_FILE, "ab")

    @staticmethod
    def open(out_dir: str | os.PathLike[str], config: RunConfig, resume: bool = True) -> RunStore:
        """Create a run directory, or resume the run already in it (``resume``).

        Raises:
            RunDirectoryError: the directory holds a run and ``resume`` is false
                (:func:`existing_run_error`), or it holds other files but no config.json.
            RunConfigMismatch: config.json exists and differs from ``config``.
            RecordError: a row other than the last of a file is unreadable, or the finished
                episodes' rows are inconsistent.
        """
        root = Path(out_dir)
        config_path = root / CONFIG_FILE
        if config_path.exists():
            if not resume:
                raise existing_run_error(root, config)
            _check_same_config(config_path, config)
            return _resume(root, config)
        if root.exists():
            if not root.is_dir():
                raise RunDirectoryError(f"{root}: not a directory")
            others = sorted(p.name for p in root.iterdir() if not p.name.endswith(TMP_SUFFIX))
            if others:
                raise RunDirectoryError(
                    f"{root}: holds {others} but no {CONFIG_FILE}; refusing to start a run there"
                )
        root.mkdir(parents=True, exist_ok=True)
        atomic_write_text(config_path, json.dumps(config.to_dict(), indent=2) + "\n")
        for name in (ATTEMPTS_FILE, EPISODES_FILE):
            (root / name).touch()
        return RunStore(root, config, [], [], Recovery(False, (), 0, 0))

    @property
    def attempts(self) -> tuple[AttemptRecord, ...]:
        """Every attempt row in file order, those of episodes still running included."""
        return tuple(self._attempts)

    @property
    def episodes(self) -> tuple[EpisodeRecord, ...]:
        """Every episode row in file order."""
        return tuple(self._episodes)

    def is_finished(self, episode: int) -> bool:
        return episode in self._finished

    def remaining(self, num_episodes: int) -> list[int]:
        """Sorted indices in ``range(num_episodes)`` without an episode row."""
        return [i for i in range(num_episodes) if i not in self._finished]

    def episode_seed(self, episode: int) -> int:
        """The seed of one of this run's episodes."""
        return episode_seed(self.config.seed, episode)

    def append_attempt(self, record: AttemptRecord) -> None:
        """Append one attempt row (flushed and fsynced).

        The row must belong to an unfinished episode of this run, with the run's episode
        seed, and attempt indices must run 0, 1, 2, ... within an episode.
        """
        self._check_episode_identity(record.episode, record.episode_seed)
        expected = self._rows_per_episode.get(record.episode, 0)
        if record.attempt != expected:
            raise RecordError(
                f"episode {record.episode}: attempt {record.attempt} appended, expected {expected}"
            )
        _append_line(self._open_file(self._attempt_file), record.to_json())
        self._attempts.append(record)
        self._rows_per_episode[record.episode] = expected + 1

    def append_episode(self, record: EpisodeRecord) -> None:
        """Append one episode row (flushed and fsynced); the episode is then finished."""
        self._check_episode_identity(record.episode, record.episode_seed)
        if (record.task, record.policy) != (self.config.task, self.config.policy):
            raise RecordError(
                f"episode {record.episode}: task/policy {record.task!r}/{record.policy!r} "
                f"differ from the run's {self.config.task!r}/{self.config.policy!r}"
            )
        rows = self._rows_per_episode.get(record.episode, 0)
        if record.attempts != rows:
            raise RecordError(
                f"episode {record.episode}: says {record.attempts} attempts, {rows} rows written"
            )
        _append_line(self._open_file(self._episode_file), record.to_json())
        self._episodes.append(record)
        self._finished.add(record.episode)

    def summarize(self) -> Summary:
        """The summary of the finished episodes."""
        done = [a for a in self._attempts if a.episode in self._finished]
        c = self.config
        return summarize(done, self._episodes, task=c.task, policy=c.policy, seed=c.seed)

    def write_summary(self) -> Summary:
        """Rewrite summary.json atomically from the finished episodes; returns the summary."""
        summary = self.summarize()
        atomic_write_text(self.root / SUMMARY_FILE, summary.to_json())
        return summary

    def recording_path(self, episode: int) -> Path:
        """``recordings/episode_XXXX.rrd`` (the folder is created)."""
        folder = self.root / RECORDINGS_DIR
        folder.mkdir(exist_ok=True)
        return folder / f"episode_{episode:04d}.rrd"

    def close(self) -> None:
        for f in (self._attempt_file, self._episode_file):
            if f is not None:
                f.close()
        self._attempt_file = self._episode_file = None

    def __enter__(self) -> RunStore:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _check_episode_identity(self, episode: int, seed: int) -> None:
        if episode in self._finished:
            raise RecordError(f"episode {episode} is already finished in {self.root}")
        if seed != self.episode_seed(episode):
            raise RecordError(
                f"episode {episode}: episode_seed {seed} is not the run's "
                f"{self.episode_seed(episode)} (use store.episode_seed)"
            )

    def _open_file(self, f: IO[bytes] | None) -> IO[bytes]:
        if f is None:
            raise RunDirectoryError(f"{self.root}: the run store is closed")
        return f


def _resume(root: Path, config: RunConfig) -> RunStore:
    episodes, episode_lines, dropped_episode_lines = _read_jsonl(
        root / EPISODES_FILE, EpisodeRecord.from_json
    )
    finished = {e.episode for e in episodes}
    if len(finished) != len(episodes):
        raise RecordError(f"{root / EPISODES_FILE}: an episode appears twice")
    attempts, attempt_lines, dropped_attempt_lines = _read_jsonl(
        root / ATTEMPTS_FILE, AttemptRecord.from_json
    )
    keep = [i for i, a in enumerate(attempts) if a.episode in finished]
    kept_attempts = [attempts[i] for i in keep]
    try:
        check_consistent(kept_attempts, episodes)
    except RecordError as e:
        raise RecordError(f"{root}: {e}") from None
    if dropped_episode_lines:
        atomic_write_bytes(root / EPISODES_FILE, b"".join(episode_lines))
    if dropped_attempt_lines or len(keep) != len(attempts):
        atomic_write_bytes(root / ATTEMPTS_FILE, b"".join(attempt_lines[i] for i in keep))
    recovery = Recovery(
        resumed=True,
        finished=tuple(sorted(finished)),
        dropped_attempt_rows=len(attempts) - len(keep),
        dropped_partial_lines=dropped_episode_lines + dropped_attempt_lines,
    )
    return RunStore(root, config, kept_attempts, episodes, recovery)


def _read_jsonl(path: Path, parse: Callable[[str], _R]) -> tuple[list[_R], list[bytes], int]:
    """Records, their raw lines (newline included) and the number of dropped last lines.

    A last line without its newline is a killed write and is dropped, as is an unreadable
    last line; an unreadable line elsewhere raises RecordError naming the file and line.
    """
    data = path.read_bytes() if path.exists() else b""
    pieces = data.split(b"\n")
    complete, partial = pieces[:-1], pieces[-1]
    dropped = 1 if partial else 0
    records: list[_R] = []
    lines: list[bytes] = []
    for number, raw in enumerate(complete, start=1):
        try:
            records.append(parse(raw.decode("utf-8")))
        except (RecordError, UnicodeDecodeError, TypeError, ValueError) as e:
            if number == len(complete) and not partial:
                dropped += 1
                break
            raise RecordError(f"{path}:{number}: unreadable row: {e}") from None
        lines.append(raw + b"\n")
    return records, lines, dropped


def read_finished(
    run_dir: str | os.PathLike[str],
) -> tuple[RunConfig, list[EpisodeRecord], list[AttemptRecord]]:
    """A run directory read without changing it: its config, the episode rows, and the
    attempt rows of finished episodes (a truncated last line, a killed write, is skipped)."""
    root = Path(run_dir)
    path = root / CONFIG_FILE
    if not path.is_file():
        raise RunDirectoryError(f"{root}: no {CONFIG_FILE}, not a run directory")
    config = RunConfig.from_dict(json.loads(path.read_text(encoding="utf-8")), str(path))
    episodes = [EpisodeRecord.from_json(line) for line in _complete_lines(root / EPISODES_FILE)]
    finished = {e.episode for e in episodes}
    attempts = [AttemptRecord.from_json(line) for line in _complete_lines(root / ATTEMPTS_FILE)]
    return config, episodes, [a for a in attempts if a.episode in finished]


def _complete_lines(path: Path) -> list[str]:
    if not path.is_file():
        return []
    return [line for line in path.read_text(encoding="utf-8").split("\n")[:-1] if line.strip()]


def config_differences(stored: dict, config: RunConfig) -> list[str]:
    """Dotted fields where a stored config.json (parsed) differs from ``config``; a field
    added since the run was made (:data:`STORE_EARLIER_VALUES`, ``config.earlier_values``)
    counts only where the run's earlier value differs from the requested one."""
    stored, requested = _versioned(stored), config.to_dict()
    earlier = _earlier_values(config)
    return [
        d
        for d in differing_fields(stored, requested)
        if d not in INFORMATIONAL_FIELDS and not _as_before(stored, requested, d, earlier)
    ]


def _versioned(stored):
    """A parsed config.json with the episode rules' version it has, or version 1 if it
    predates the field."""
    return {"protocol": UNVERSIONED_PROTOCOL, **stored} if isinstance(stored, dict) else stored


def _check_same_config(path: Path, config: RunConfig) -> None:
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise RunDirectoryError(f"{path}: cannot read the stored run config: {e}") from None
    diffs = config_differences(stored, config)
    stored, requested = _versioned(stored), config.to_dict()
    if "protocol" in diffs:  # named first: other differences matter only under the same rules
        raise RunConfigMismatch(
            str(path),
            "protocol",
            f"the run was made under episode rules version {lookup_dotted(stored, 'protocol')!r} and this "
            f"code runs version {config.protocol}; results of different rules do not mix, use "
            "another --out directory",
        )
    # Settings first: the environment matters only for the same config.
    diffs.sort(key=lambda d: d.split(".")[0] == "environment")
    if diffs:
        first = diffs[0]
        also = f" (also differs: {', '.join(diffs[1:])})" if len(diffs) > 1 else ""
        was = _stored_value(stored, first, _earlier_values(config))
        values = f"stored {was!r}, requested {lookup_dotted(requested, first)!r}"
        if first.split(".")[0] == "environment":
            why = (
                "the run was made with other package versions or torch threads (its config.json's "
                "environment) and results of different versions do not mix: resume it where they "
                "match (constraints.txt pins the committed results' versions), or use another --out directory"
            )
        else:
            why = "a run resumes only with the same config, use another --out directory"
        raise RunConfigMismatch(str(path), first, f"{values}; {why}{also}")


def existing_run_error(out_dir: str | os.PathLike[str], config: RunConfig) -> RunDirectoryError:
    """The error for starting ``config`` without resuming in a directory that holds a run.

    It names the run the directory holds (task, policy, seed, episodes finished) and
    suggests ``--resume`` only where resuming would be accepted, that is where the stored
    config matches ``config``; otherwise it says why resuming would be refused.
    """
    root = Path(out_dir)
    path = root / CONFIG_FILE
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        return RunDirectoryError(f"{path}: cannot read the stored run config: {e}")
    held = {k: stored.get(k, "?") for k in ("task", "policy", "seed")} if isinstance(stored, dict) else {}
    finished = len(_complete_lines(root / EPISODES_FILE)) if (root / EPISODES_FILE).is_file() else 0
    what = ", ".join(f"{k} {v}" for k, v in held.items()) + f", {finished} episodes finished"
    try:
        _check_same_config(path, config)
    except RunConfigMismatch as e:
        return RunDirectoryError(
            f"{root} holds another run ({what}), which --resume would refuse: field '{e.field}': {e.problem}"
        )
    return RunDirectoryError(
        f"{root} already holds this run ({what}): pass --resume to continue it, or choose another --out"
    )


def _earlier_values(config: RunConfig) -> dict[str, Any]:
    return {**STORE_EARLIER_VALUES, **config.earlier_values}


def _as_before(stored: dict, requested: dict, dotted: str, earlier: Mapping[str, Any]) -> bool:
    """True when ``dotted`` differs only because ``stored`` predates it: the value runs had
    before it (or :data:`UNRECORDED`) is what ``requested`` holds."""
    return _stored_value(stored, dotted, earlier) in (UNRECORDED, lookup_dotted(requested, dotted))


def _stored_value(stored: dict, dotted: str, earlier: Mapping[str, Any]):
    """The stored value, or for a later field the stored config lacks, the value it had."""
    value = lookup_dotted(stored, dotted)
    return earlier.get(dotted, value) if value == "<absent>" else value


def _append_line(f: IO[bytes], line: str) -> None:
    f.write(line.encode("utf-8") + b"\n")
    f.flush()
    os.fsync(f.fileno())


def _check_seed(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative int, got {value!r}")
