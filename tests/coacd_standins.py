"""Stand-in CoACD workers for the decomposition-isolation tests, run in the child process.

Each has the worker signature of :func:`hggd_sim.objects.coacd_process.coacd_parts` and is
named to the child by its import path (``coacd_standins:segfault``); this module imports
nothing heavy, so a child starts quickly.
"""

from __future__ import annotations

import ctypes
import os
import time

import numpy as np

#: A mesh wider than this (metres) makes :func:`segfault_if_wide` crash.
WIDE_M = 0.05


def segfault(vertices: np.ndarray, faces: np.ndarray, **_) -> list[np.ndarray]:
    ctypes.string_at(0)  # reads address 0: SIGSEGV
    raise AssertionError("unreachable")


def abort(vertices: np.ndarray, faces: np.ndarray, **_) -> list[np.ndarray]:
    os.abort()  # SIGABRT, as a failed C++ assertion


def hang(vertices: np.ndarray, faces: np.ndarray, pid_file: str = "", **_) -> list[np.ndarray]:
    """Sleeps for an hour, first writing this process's pid to ``pid_file`` if given."""
    if pid_file:
        with open(pid_file + ".tmp", "w") as f:
            f.write(str(os.getpid()))
        os.replace(pid_file + ".tmp", pid_file)
    time.sleep(3600)
    raise AssertionError("unreachable")


def raises(vertices: np.ndarray, faces: np.ndarray, **_) -> list[np.ndarray]:
    raise RuntimeError("no cutting plane found")


def no_parts(vertices: np.ndarray, faces: np.ndarray, **_) -> list[np.ndarray]:
    return []


def own_hull(vertices: np.ndarray, faces: np.ndarray, **kwargs) -> list[np.ndarray]:
    """One part, the mesh's own vertices (the exact hull of a convex mesh), offset in x by the
    threshold so a test can see that the parameters reached the child."""
    return [vertices + np.array([kwargs["threshold"], 0.0, 0.0])]


def segfault_if_wide(vertices: np.ndarray, faces: np.ndarray, **kwargs) -> list[np.ndarray]:
    if np.ptp(vertices, axis=0).max() > WIDE_M:
        segfault(vertices, faces)
    return [vertices]
