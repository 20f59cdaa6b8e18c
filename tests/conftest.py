"""Shared test setup: headless rendering, and a throwaway cache so tests never touch ~/.cache."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import trimesh  # noqa: E402

#: The oracle policy at the default sampling density: the episode tests' fast detector.
ORACLE_FAST = os.path.join(os.path.dirname(__file__), "data", "oracle-fast.toml")
#: A task of 2-3 packed novel objects and at most 4 attempts: the end-to-end run tests' task.
SMALL_TASK = """
name = "small"
[scene]
layout = "packed"
objects = "ycb-test"
num_objects = [2, 3]
[episode]
max_attempts = 4
"""


def fresh_cache(tmp_path_factory, name: str = "cache") -> str:
    """A new cache root for one test or module, for ``HGGD_SIM_CACHE``.

    Its ``object_grasps/`` is one folder shared by the whole session (and its xdist workers):
    an entry is named by the object's content hash and every sampling parameter and written
    atomically, so a hit holds what a fresh sampling would store, and each object is sampled
    once per session instead of once per test. Every other cache folder is the test's own.
    """
    base = tmp_path_factory.getbasetemp()
    shared = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "shared-object-grasps"
    shared.mkdir(exist_ok=True)
    root = tmp_path_factory.mktemp(name)
    (root / "object_grasps").symlink_to(shared, target_is_directory=True)
    return str(root)


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("HGGD_SIM_CACHE", fresh_cache(tmp_path_factory))


@pytest.fixture
def box_object():
    """A 5 x 5 x 8 cm box as a SimObject (its single hull is the box itself)."""
    from hggd_sim.objects.library import SimObject
    from hggd_sim.objects.prepare import prepare_mesh

    mesh = prepare_mesh(trimesh.creation.box([0.05, 0.05, 0.08]), "box", "box", "test")
    return SimObject(mesh, (mesh.vertices.copy(),), 0.15, 1.0)


@pytest.fixture
def make_box():
    """A factory: make_box(extents, name="box", mass=0.15) -> SimObject."""
    return make_box_object


def make_box_object(extents, name="box", mass=0.15):
    from hggd_sim.objects.library import SimObject
    from hggd_sim.objects.prepare import prepare_mesh

    mesh = prepare_mesh(trimesh.creation.box(extents), name, name, "test")
    return SimObject(mesh, (np.asarray(mesh.vertices).copy(),), mass, 1.0)


#: A tiny packed task (2-3 novel objects, 3 attempts): the experiment runner tests' cell.
TINY_TASK = """
name = "tiny"
[scene]
layout = "packed"
objects = "ycb-test"
num_objects = [2, 3]
[episode]
max_attempts = 3
"""


@pytest.fixture
def tiny_experiment(tmp_path):
    """A writer of experiment TOMLs over :data:`TINY_TASK`: ``TASK`` in the body names it,
    ``"ORACLE"`` the fast oracle policy file."""

    def write(body: str):
        (tmp_path / "tiny.toml").write_text(TINY_TASK)
        path = tmp_path / "exp.toml"
        body = body.replace("TASK", str(tmp_path / "tiny.toml")).replace('"ORACLE"', repr(ORACLE_FAST))
        path.write_text(body)
        return path

    return write
