"""The packages a wheel carries: hggd_sim's own, plus the checkout's data folders.

pyproject.toml holds the metadata; this file holds only what it cannot write: a package list
that is both found on disk and extended. Each folder of ``DATA`` becomes the package
``hggd_sim._data.<folder>``, so a wheel installs ``tasks/pile.toml`` as
``hggd_sim/_data/tasks/pile.toml`` (the checkout's layout, which ``hggd_sim/paths.py`` reads
from either place). An editable install maps those packages back onto the checkout's folders.
Only the files the globs match go in (``include-package-data`` is off);
``tests/test_packaging.py`` checks that they are every file the package reads.
"""

from setuptools import find_namespace_packages, setup

#: Checkout folder -> the globs (relative to it) of the files a wheel carries.
DATA = {
    "tasks": ["**/*.toml"],
    "policies": ["**/*.toml"],
    "train": ["**/*.toml", "cards/*.train.json"],
    "assets": [
        "decompositions/*.npz",
        "checkpoints/*.pt",
        "checkpoints/*.md",
        "checkpoints/*.train.json",
    ],
}

setup(
    packages=[
        *find_namespace_packages(include=["hggd_sim", "hggd_sim.*"]),
        *(f"hggd_sim._data.{folder}" for folder in DATA),
    ],
    package_dir={f"hggd_sim._data.{folder}": folder for folder in DATA},
    package_data={f"hggd_sim._data.{folder}": globs for folder, globs in DATA.items()},
)
