"""Where the project's files live, resolved from the package, never from the working directory."""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parent
REPO_ROOT = PACKAGE_ROOT.parent
ASSETS_DIR = REPO_ROOT / "assets"
TASKS_DIR = REPO_ROOT / "tasks"
POLICIES_DIR = REPO_ROOT / "policies"
EXPERIMENTS_DIR = REPO_ROOT / "experiments"

#: Decompositions committed with the project (read-only lookups).
BUNDLED_DECOMPOSITIONS = ASSETS_DIR / "decompositions"


def cache_root() -> Path:
    """The user cache root: ``$HGGD_SIM_CACHE`` or ``~/.cache/hggd_sim``."""
    env = os.environ.get("HGGD_SIM_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "hggd_sim"
