"""Every object of the default sets loads from the committed decompositions and compiles."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hggd_sim.objects import decompose
from hggd_sim.objects.library import load_object
from hggd_sim.objects.sets import DEFAULT_SETS, resolve_objects
from hggd_sim.render.camera import CameraSpec
from hggd_sim.scene.builder import build_spec
from hggd_sim.scene.physics import PhysicsOptions


@pytest.mark.parametrize("set_name", DEFAULT_SETS)
def test_default_set_loads_from_committed_cache_and_compiles(set_name, monkeypatch):
    def no_coacd(mesh, params):
        raise AssertionError(f"{mesh.name} is not in the committed decomposition cache")

    monkeypatch.setattr(decompose, "run_coacd", no_coacd)
    objects = [load_object(s) for s in resolve_objects(set_name)]
    assert len(objects) >= {"procedural-wide": 24}.get(set_name, 40)
    for start in range(0, len(objects), 12):
        group = objects[start : start + 12]
        poses = [(np.array([0.3 * k, 2.0, 0.2]), np.array([1.0, 0, 0, 0])) for k in range(len(group))]
        model = build_spec(group, poses, CameraSpec(), PhysicsOptions(), robot=None).compile()
        for k, obj in enumerate(group):
            body = model.body(f"object_{k:02d}")
            assert body.mass[0] == pytest.approx(obj.mass_kg, rel=1e-3), obj.name
            assert 0.005 < obj.mass_kg < 2.0, obj.name
            assert np.all(model.body_inertia[body.id] > 0), obj.name
        data = mujoco.MjData(model)
        mujoco.mj_step(model, data, nstep=5)
        assert np.all(np.isfinite(data.qpos))
