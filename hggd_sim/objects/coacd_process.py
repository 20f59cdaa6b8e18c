"""CoACD in a child process, so that a native crash or a hang costs one mesh, not the run.

CoACD is native code: on some meshes it segfaults or aborts, which would take the calling
Python process with it, and nothing bounds how long it runs. :func:`run_isolated` runs a
worker (by default :func:`coacd_parts`) in a fresh interpreter and reads the convex parts
back from a temporary folder. A child that dies of a signal, runs past its timeout or whose
worker raises is reported as :class:`DecompositionFailed`, whose :class:`Failure` the
decomposition cache remembers; a child that cannot run at all (the worker does not import,
the child was interrupted) is :class:`CoacdUnavailable`, which is not the mesh's fault and
is not remembered.

The child is ``python -c`` started with ``subprocess``. It imports numpy, this module and
the worker's module only: neither trimesh nor the caller's ``__main__`` (which
multiprocessing's "spawn" would re-import, re-running a script without a main guard). The
worker is named by its import path, ``"package.module:function"``, and called as
``worker(vertices, faces, **coacd_kwargs)`` returning a list of (V_k, 3) vertex arrays; the
parent's ``sys.path`` is handed on, so any function the parent can import can stand in
(tests pass workers that crash or hang).
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
import json
import os
import signal
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hggd_sim.errors import ConfigError, HggdSimError, MeshError

#: Seconds one decomposition may run before its child is killed. CoACD takes seconds to a few
#: minutes on the objects of the shipped sets; a finer user mesh may take longer.
DEFAULT_TIMEOUT_S = 900.0
#: The worker a child runs unless told otherwise (``"module:function"``).
COACD_WORKER = "hggd_sim.objects.coacd_process:coacd_parts"
#: Signals that stop a child from outside (Ctrl-C, a shutdown) rather than because of its mesh.
INTERRUPT_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM, signal.SIGHUP})

_EXIT_WORKER_RAISED = 3
_EXIT_CANNOT_RUN = 4
_BOOT = (
    "import sys; sys.path[:0] = sys.argv[2:]; "
    "from hggd_sim.objects.coacd_process import child_main; sys.exit(child_main(sys.argv[1]))"
)


@dataclass(frozen=True)
class Failure:
    """How a decomposition failed, as the cache remembers it.

    Attributes:
        kind: "signal" (the child died of a signal), "timeout" (it was killed after
            ``timeout_s``) or "error" (the worker raised, or CoACD returned no usable part).
        reason: one line for a person.
        timeout_s: the time limit the child ran under (seconds).
        signal: the signal number for kind "signal", else None.
        coacd_version: the installed CoACD that failed; another version is tried afresh.
    """

    kind: Literal["signal", "timeout", "error"]
    reason: str
    timeout_s: float
    signal: int | None = None
    coacd_version: str | None = None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, payload: dict[str, Any], source: str) -> Failure:
        """Read a failure back; a missing or mistyped field raises ConfigError naming ``source``."""
        try:
            failure = cls(
                kind=payload["kind"],
                reason=str(payload["reason"]),
                timeout_s=float(payload["timeout_s"]),
                signal=None if payload.get("signal") is None else int(payload["signal"]),
                coacd_version=payload.get("coacd_version"),
            )
        except KeyError as exc:
            raise ConfigError(source, str(exc.args[0]), "missing") from exc
        except (TypeError, ValueError) as exc:
            raise ConfigError(source, "", f"not a valid failure record ({exc})") from exc
        if failure.kind not in ("signal", "timeout", "error"):
            raise ConfigError(source, "kind", f"'{failure.kind}' is not signal, timeout or error")
        return failure

    def holds_for(self, timeout_s: float) -> bool:
        """Whether a new try with this CoACD and ``timeout_s`` would fail the same way: not
        when CoACD was upgraded since, nor, for a timeout, when the new limit is longer."""
        if self.coacd_version != coacd_version():
            return False
        return not (self.kind == "timeout" and timeout_s > self.timeout_s)


class DecompositionFailed(MeshError):
    """CoACD failed on a mesh in a way that repeats (crash, hang, error); ``failure`` says how,
    ``marker`` is the cache file that remembers it (None until one is written)."""

    def __init__(self, source: str, failure: Failure, marker: Path | None = None) -> None:
        self.failure, self.marker = failure, marker
        problem = failure.reason
        if marker is not None:
            problem += f" (remembered in {marker}; delete it to try again)"
        super().__init__(source, problem)


class CoacdUnavailable(HggdSimError):
    """The CoACD child could not do its work for a reason other than its mesh."""


@functools.cache
def coacd_version() -> str | None:
    """The installed CoACD's version, read from its metadata (no import), or None."""
    try:
        return importlib.metadata.version("coacd")
    except importlib.metadata.PackageNotFoundError:
        return None


def coacd_parts(vertices: np.ndarray, faces: np.ndarray, **coacd_kwargs: Any) -> list[np.ndarray]:
    """The default worker: CoACD in this process. ``vertices`` (V, 3) float64 metres, ``faces``
    (F, 3) int64; ``coacd_kwargs`` are ``coacd.run_coacd``'s. Returns each part's vertices,
    (V_k, 3) float64, leaving out parts of fewer than 4 vertices."""
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(vertices, faces), **coacd_kwargs)
    return [np.asarray(v, dtype=np.float64) for v, _ in parts if len(v) >= 4]


def run_isolated(
    vertices: np.ndarray,
    faces: np.ndarray,
    label: str,
    coacd_kwargs: dict[str, Any],
    timeout_s: float = DEFAULT_TIMEOUT_S,
    worker: str = COACD_WORKER,
) -> list[np.ndarray]:
    """Run ``worker`` on one mesh in a child process; its parts, (V_k, 3) float64 each.

    Raises DecompositionFailed (naming ``label``) if the child dies of a signal, runs past
    ``timeout_s`` seconds (it is then killed) or its worker raises; CoacdUnavailable if the
    child cannot run; ConfigError for a bad ``timeout_s`` or ``worker``.
    """
    if not timeout_s > 0:
        raise ConfigError(
            "decomposition", "timeout_s", f"must be a positive number of seconds, got {timeout_s}"
        )
    if ":" not in worker:
        raise ConfigError("decomposition", "worker", f"'{worker}' is not of the form 'module:function'")
    version = coacd_version()
    with tempfile.TemporaryDirectory(prefix="hggd-coacd-") as tmp:
        folder = Path(tmp)
        np.savez(
            folder / "mesh.npz", vertices=np.asarray(vertices, np.float64), faces=np.asarray(faces, np.int64)
        )
        request = {"worker": worker, "kwargs": coacd_kwargs, "parent_pid": os.getpid()}
        (folder / "request.json").write_text(json.dumps(request))
        command = [sys.executable, "-c", _BOOT, str(folder), *sys.path]
        try:
            done = subprocess.run(command, capture_output=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            reason = f"CoACD ran past the {timeout_s:g} s timeout and was stopped"
            raise DecompositionFailed(label, Failure("timeout", reason, timeout_s, None, version)) from None
        except OSError as exc:
            raise CoacdUnavailable(f"{label}: cannot start a child process for CoACD ({exc})") from exc
        code, stderr = done.returncode, _tail(done.stderr)
        if code < 0 and -code in INTERRUPT_SIGNALS:
            raise CoacdUnavailable(f"{label}: the CoACD child was stopped by {_signal_name(-code)}")
        if code < 0:
            reason = f"CoACD crashed: its child process died of signal {-code} ({_signal_name(-code)})"
            raise DecompositionFailed(label, Failure("signal", reason, timeout_s, -code, version))
        if code == _EXIT_WORKER_RAISED:
            reason = f"CoACD raised {(folder / 'error.txt').read_text()}"
            raise DecompositionFailed(label, Failure("error", reason, timeout_s, None, version))
        if code != 0:
            raise CoacdUnavailable(f"{label}: the CoACD child exited with status {code}: {stderr}")
        with np.load(folder / "parts.npz") as data:
            return [data[k] for k in sorted(data.files)]


def child_main(folder: str) -> int:
    """The child's side of :func:`run_isolated`: read the request in ``folder``, run the worker,
    write ``parts.npz`` (or ``error.txt``). Returns the exit status."""
    path = Path(folder)
    request = json.loads((path / "request.json").read_text())
    _end_with_parent(int(request["parent_pid"]))
    with np.load(path / "mesh.npz") as data:
        vertices, faces = data["vertices"], data["faces"]
    module_name, _, name = request["worker"].partition(":")
    try:
        worker = getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError) as exc:
        print(f"cannot import the worker '{request['worker']}': {exc}", file=sys.stderr)
        return _EXIT_CANNOT_RUN
    try:
        parts = worker(vertices, faces, **request["kwargs"])
    except ImportError as exc:  # a missing package, not a property of the mesh
        print(f"the worker '{request['worker']}' cannot import {exc.name}: {exc}", file=sys.stderr)
        return _EXIT_CANNOT_RUN
    except Exception as exc:
        text = " ".join(f"{type(exc).__name__}: {exc}".split())
        (path / "error.txt").write_text(text[:500])
        return _EXIT_WORKER_RAISED
    np.savez(path / "parts.npz", **{f"part_{k:04d}": np.asarray(p, np.float64) for k, p in enumerate(parts)})
    return 0


def _end_with_parent(parent_pid: int) -> None:
    """Make sure this child does not outlive its parent (a killed run must not leave CoACD
    running): on Linux the kernel sends it SIGKILL when the parent dies; elsewhere a thread
    polls for the parent (which needs CoACD to release the GIL now and then)."""
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        if ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL) == 0:
            if os.getppid() != parent_pid:  # the parent died before the request took hold
                os._exit(1)
            return
    from hggd_sim.workers import exit_with_parent

    if os.getppid() != parent_pid:
        os._exit(1)
    exit_with_parent()


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return "unknown signal"


def _tail(stderr: bytes, lines: int = 3) -> str:
    text = stderr.decode("utf-8", errors="replace").strip().splitlines()
    return " | ".join(text[-lines:]) or "(no output)"
