"""Every object of the default sets loads from the committed decompositions and compiles, and
every committed decomposition belongs to one of them."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hggd_sim.objects import decompose
from hggd_sim.objects.library import load_object
from hggd_sim.objects.sets import DEFAULT_SETS, resolve_objects
from hggd_sim.paths import BUNDLED_DECOMPOSITIONS
from hggd_sim.render.camera import CameraSpec
from hggd_sim.scene.builder import build_spec
from hggd_sim.scene.physics import PhysicsOptions


@pytest.fixture(scope="module")
def default_objects():
    """set name -> its objects, loaded with CoACD forbidden (every hull from the cache)."""

    def no_coacd(mesh, params, *args, **kwargs):
        raise AssertionError(f"{mesh.name} is not in the committed decomposition cache")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(decompose, "run_coacd", no_coacd)
        return {name: [load_object(s) for s in resolve_objects(name)] for name in DEFAULT_SETS}


@pytest.mark.parametrize("set_name", DEFAULT_SETS)
def test_default_set_loads_from_committed_cache_and_compiles(set_name, default_objects):
    objects = default_objects[set_name]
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


def test_every_committed_decomposition_belongs_to_a_default_object(default_objects):
    """An entry no object's content hash names is stale: re-key it (see CHANGELOG) or drop it."""
    prefixes = {o.mesh.content_hash[:16] for objects in default_objects.values() for o in objects}
    keys = {decompose.DecompositionParams().key(), decompose.EARLIER_DEFAULTS.key()}
    entries = sorted(p.name for p in BUNDLED_DECOMPOSITIONS.glob("*.npz"))
    assert entries
    stale = [e for e in entries if e.removesuffix(".npz").split("-")[0] not in prefixes]
    assert not stale, f"committed decompositions of no default object: {stale}"
    assert not [e for e in entries if e.removesuffix(".npz").split("-")[1] not in keys]
