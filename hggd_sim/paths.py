"""Where the project's files live, resolved from the package, never from the working directory.

The tasks, policies, training files and committed assets sit at the top of the checkout
(``tasks/``, ``policies/``, ``train/``, ``assets/``). A wheel carries the same folders, with the
same layout, as ``hggd_sim/_data/`` (``setup.py`` maps them there). :data:`DATA_ROOT` is
whichever of the two this copy of the package has, so every path below, and every path a
policy or training file gives relative to the project (``assets/checkpoints/hggd-v1.pt``),
means the same file in a checkout, an editable install and a wheel install.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parent
#: The folder above the package: the checkout in a source or editable install. Only
#: checkout-only things (:data:`EXPERIMENTS_DIR`, display names of result folders) use it; in a
#: wheel install it is ``site-packages``.
REPO_ROOT = PACKAGE_ROOT.parent
#: Where a wheel puts the checkout's data folders, inside the package.
INSTALLED_DATA_DIR = "_data"


def data_root(package_root: Path) -> Path:
    """The folder that holds ``tasks/``, ``policies/``, ``train/`` and ``assets/`` for a package folder.

    ``package_root/_data`` when it exists (a wheel install), else the checkout around the
    package (``package_root``'s parent).
    """
    installed = package_root / INSTALLED_DATA_DIR
    return installed if installed.is_dir() else package_root.parent


DATA_ROOT = data_root(PACKAGE_ROOT)
TASKS_DIR = DATA_ROOT / "tasks"
POLICIES_DIR = DATA_ROOT / "policies"
#: Training files: the shipped checkpoint's stages and the NMG ablations.
TRAIN_DIR = DATA_ROOT / "train"
ASSETS_DIR = DATA_ROOT / "assets"
#: Trained HGGD weights with their model cards.
CHECKPOINTS_DIR = ASSETS_DIR / "checkpoints"
#: Decompositions committed with the project (read-only lookups).
BUNDLED_DECOMPOSITIONS = ASSETS_DIR / "decompositions"
#: Benchmarks, experiment specs and their results: in the checkout only, not in a wheel.
EXPERIMENTS_DIR = REPO_ROOT / "experiments"


def cache_root() -> Path:
    """The user cache root: ``$HGGD_SIM_CACHE`` or ``~/.cache/hggd_sim``."""
    env = os.environ.get("HGGD_SIM_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "hggd_sim"
