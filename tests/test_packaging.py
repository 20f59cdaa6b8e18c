"""What a wheel carries, read from the setuptools configuration without building one.

setuptools' own ``build_py`` command, configured from ``setup.py`` and ``pyproject.toml``,
lists every module and data file it would copy into the wheel. The tests check that list
against the files the package reads at run time: everything under the package and under the
checkout's data folders, every folder :mod:`hggd_sim.paths` names, every checkpoint a shipped
policy loads; and that nothing else (tests, experiments, caches) goes in.
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import pytest

from hggd_sim import paths

REPO = paths.REPO_ROOT
pytestmark = pytest.mark.skipif(
    paths.DATA_ROOT != REPO or not (REPO / "setup.py").is_file(), reason="needs the source checkout"
)
#: The names in hggd_sim.paths that are not run-time data (the checkout and package roots,
#: the checkout-only experiments folder).
NOT_DATA = {"PACKAGE_ROOT", "REPO_ROOT", "DATA_ROOT", "EXPERIMENTS_DIR"}


def _is_cache(path: Path) -> bool:
    return any(part == "__pycache__" or part.startswith(".") for part in path.parts) or path.suffix == ".pyc"


@pytest.fixture(scope="module")
def wheel() -> dict[str, Path]:
    """Wheel path (posix, from the wheel's root) -> the checkout file it is copied from."""
    from distutils.core import run_setup  # setuptools' copy of distutils (its distutils-precedence.pth)

    cwd = os.getcwd()
    os.chdir(REPO)  # setup.py's package search and package_dir are relative to its folder
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dist = run_setup(str(REPO / "setup.py"), stop_after="config")
            build_py = dist.get_command_obj("build_py")
            build_py.ensure_finalized()
            assert not dist.include_package_data, "pyproject.toml: include-package-data must be false"
            files = {}
            for package, _module, filename in build_py.find_all_modules():
                files[f"{package.replace('.', '/')}/{Path(filename).name}"] = (REPO / filename).resolve()
            for _package, src_dir, build_dir, names in build_py.data_files:
                target = Path(build_dir).relative_to(build_py.build_lib)
                for name in names:
                    files[(target / name).as_posix()] = (REPO / src_dir / name).resolve()
    finally:
        os.chdir(cwd)
    return files


def _data_folders(wheel: dict[str, Path]) -> set[Path]:
    """The checkout folders mapped into ``hggd_sim/_data/`` (tasks, policies, assets)."""
    prefix = f"hggd_sim/{paths.INSTALLED_DATA_DIR}/"
    return {REPO / w[len(prefix) :].split("/")[0] for w in wheel if w.startswith(prefix)}


def _under(path: Path, folders: set[Path]) -> bool:
    return any(path.resolve().is_relative_to(f.resolve()) for f in folders)


def test_data_keeps_the_checkout_layout(wheel):
    prefix = f"hggd_sim/{paths.INSTALLED_DATA_DIR}/"
    data = {w: src for w, src in wheel.items() if w.startswith(prefix)}
    assert {"tasks", "policies", "assets"} <= {f.name for f in _data_folders(wheel)}
    for target, source in data.items():
        assert target == prefix + source.relative_to(REPO.resolve()).as_posix()


def test_every_file_the_package_reads_is_carried(wheel):
    carried = set(wheel.values())
    for folder in sorted({REPO / "hggd_sim", *_data_folders(wheel)}):
        files = [p for p in sorted(folder.rglob("*")) if p.is_file() and not _is_cache(p.relative_to(REPO))]
        assert files, f"{folder} holds no files"
        missing = [p.relative_to(REPO).as_posix() for p in files if p.resolve() not in carried]
        assert not missing, f"not in the wheel (add a glob to setup.py's DATA): {missing}"


def test_every_folder_paths_names_is_carried(wheel):
    folders = _data_folders(wheel)
    named = {k: v for k, v in vars(paths).items() if isinstance(v, Path) and k not in NOT_DATA}
    assert {"TASKS_DIR", "POLICIES_DIR", "ASSETS_DIR", "BUNDLED_DECOMPOSITIONS"} <= set(named)
    for name, path in sorted(named.items()):
        assert _under(path, folders), f"hggd_sim.paths.{name} = {path} is in no folder setup.py maps"
        assert path.resolve().is_relative_to(paths.DATA_ROOT.resolve()), f"{name} is not under DATA_ROOT"


def test_the_checkpoints_of_the_shipped_policies_are_carried(wheel):
    from hggd_sim.detectors.hggd.detector import DEFAULT_CHECKPOINT
    from hggd_sim.detectors.registry import load_policy

    carried = set(wheel.values())
    assert DEFAULT_CHECKPOINT.resolve() in carried
    checked = 0
    for toml in sorted(paths.POLICIES_DIR.rglob("*.toml")):
        policy = load_policy(toml)
        resolve = getattr(policy.settings, "checkpoint_path", None)
        if resolve is None:
            continue
        path = Path(resolve())
        # A checkpoint the checkout has ships with it; others are trained by the user (runs/).
        if path.is_file():
            assert path.resolve() in carried, f"{toml.relative_to(REPO)}: {path} is not in the wheel"
            checked += 1
    assert checked >= 2


def test_nothing_but_the_package_and_its_data(wheel):
    allowed = {REPO / "hggd_sim", *_data_folders(wheel)}
    assert not _under(REPO / "tests", allowed) and not _under(REPO / "experiments", allowed)
    for target, source in wheel.items():
        assert target.startswith("hggd_sim/"), target
        assert _under(source, allowed), f"{source} comes from outside the package and its data"
        assert not _is_cache(Path(target)), target


def test_only_paths_names_the_project_folders():
    # A location from the package file, or a named folder under a root, belongs in hggd_sim.paths.
    pattern = re.compile(r"Path\(__file__\)|dirname\(__file__\)|(DATA_ROOT|REPO_ROOT) / [\"']")
    offenders = [
        p.relative_to(REPO).as_posix()
        for p in sorted((REPO / "hggd_sim").rglob("*.py"))
        if p.name != "paths.py" and pattern.search(p.read_text(encoding="utf-8"))
    ]
    assert not offenders, f"resolve paths through hggd_sim.paths instead: {offenders}"


def test_data_root_prefers_the_copy_inside_the_package(tmp_path):
    package = tmp_path / "site-packages" / "hggd_sim"
    package.mkdir(parents=True)
    assert paths.data_root(package) == tmp_path / "site-packages"
    (package / paths.INSTALLED_DATA_DIR / "tasks").mkdir(parents=True)
    assert paths.data_root(package) == package / paths.INSTALLED_DATA_DIR
    assert paths.DATA_ROOT == REPO and paths.TASKS_DIR == REPO / "tasks"


def test_a_missing_data_folder_is_named_in_the_error(tmp_path):
    from hggd_sim.config import spec_path
    from hggd_sim.errors import ConfigError

    with pytest.raises(ConfigError, match=r"tasks.*does not exist.*task files"):
        spec_path("pile", tmp_path / "tasks", "task")
    assert spec_path("pile", paths.TASKS_DIR, "task") == paths.TASKS_DIR / "pile.toml"
