"""The machine a run ran on and the code it ran, as its config.json records them (no torch import)."""

from __future__ import annotations

import functools
import os
import platform
import subprocess


@functools.cache
def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``, else ``platform.processor()``) and core count."""
    name = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            name = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        pass
    name = name or platform.processor() or platform.machine() or "unknown CPU"
    return f"{name}, {os.cpu_count()} cores"


@functools.cache
def code_revision(package_dir: str | None = None) -> str:
    """The hggd-sim code a run was made with: the package version, and where the package is
    imported from a git checkout, ``+g<commit>`` with ``.dirty`` when tracked files differ
    from that commit (e.g. ``0.1.0+g527df99c1a2b.dirty``). Reading git is best effort: without
    git, or outside a checkout, it is the version alone."""
    from hggd_sim import __version__

    where = package_dir or os.path.dirname(os.path.abspath(__file__))

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(
                ["git", "-C", where, *args], capture_output=True, text=True, timeout=10, check=False
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "--short=12", "HEAD")
    if not commit:
        return __version__
    dirty = git("status", "--porcelain", "--untracked-files=no")
    return f"{__version__}+g{commit}{'.dirty' if dirty else ''}"
