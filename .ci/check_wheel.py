"""Check an installed hggd_sim wheel against the checkout it was built from.

Usage: ``python check_wheel.py REPO WHEEL``, run by the interpreter of the venv the wheel was
installed into, from a folder outside REPO. Exits non-zero with a message when the imported
hggd_sim is the checkout's, when the wheel holds files it should not (tests, experiments,
caches), or when its tasks, policies or checkpoints differ from the checkout's.
"""

from __future__ import annotations

import hashlib
import sys
import zipfile
from pathlib import Path


def fail(message: str) -> None:
    sys.exit(f"check_wheel: {message}")


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_contents(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
    # Only the package and its dist-info: no tests/, experiments/ (benchmarks, results), caches.
    stray = [
        n
        for n in names
        if not n.startswith(("hggd_sim/", "hggd_sim-")) or "__pycache__" in n or n.endswith(".pyc")
    ]
    if stray:
        fail(f"{wheel.name} holds files it should not: {stray[:10]}")
    print(f"wheel: {wheel.name}, {len(names)} files, {wheel.stat().st_size / 2**20:.1f} MiB")


def check_install(repo: Path) -> None:
    import hggd_sim
    from hggd_sim import paths
    from hggd_sim.detectors.registry import available_policies, load_policy, policy_settings_dict
    from hggd_sim.task import available_tasks

    module = Path(hggd_sim.__file__).resolve()
    print(f"hggd_sim imported from {module}")
    if module.is_relative_to(repo):
        fail(f"hggd_sim was imported from the checkout ({module}), not from the wheel")
    if not paths.DATA_ROOT.resolve().is_relative_to(module.parent):
        fail(f"the installed package reads its data from {paths.DATA_ROOT}, outside itself")
    for kind, installed, checkout in (
        ("tasks", available_tasks(), sorted(p.stem for p in (repo / "tasks").glob("*.toml"))),
        ("policies", available_policies(), sorted(p.stem for p in (repo / "policies").glob("*.toml"))),
        (
            "training files",
            sorted(p.stem for p in paths.TRAIN_DIR.glob("*.toml")),
            sorted(p.stem for p in (repo / "train").glob("*.toml")),
        ),
    ):
        if installed != checkout:
            fail(f"the wheel's {kind} {installed} are not the checkout's {checkout}")
    for name in ("hggd", "ablation/hggd-v1"):
        policy = load_policy(name)
        shipped = Path(policy.settings.checkpoint_path())
        checkout = repo / shipped.relative_to(paths.DATA_ROOT)
        if policy_settings_dict(policy)["checkpoint_sha256"] != sha256(checkout):
            fail(f"policy {name}: the wheel's checkpoint {shipped} differs from the checkout's")


def main() -> None:
    repo, wheel = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
    check_contents(wheel)
    check_install(repo)
    print("check_wheel: ok")


if __name__ == "__main__":
    main()
