"""Pad contacts and their normal forces, evaluated on a scratch copy of the state."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hggd_sim.viz.contacts import pad_contacts

XML = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="box" pos="0 0 0.05">
      <freejoint/>
      <geom name="pad" type="box" size="0.05 0.05 0.05" mass="2.0"/>
    </body>
    <geom name="far" type="sphere" size="0.01" pos="0.5 0.5 0.5"/>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def resting():
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    for _ in range(500):  # settle
        mujoco.mj_step(model, data)
    return model, data


def test_resting_box_carries_its_weight_along_the_normal(resting):
    model, data = resting
    pad = np.zeros(model.ngeom, dtype=bool)
    pad[model.geom("pad").id] = True
    qpos = data.qpos.copy()
    c = pad_contacts(model, data, pad, mujoco.MjData(model))
    np.testing.assert_array_equal(data.qpos, qpos)  # the live state is untouched
    assert len(c.forces_n) >= 1
    np.testing.assert_allclose(c.forces_n.sum(), 2.0 * 9.81, rtol=0.02)
    # the pad is geom2 of the floor-box contacts: its normals are flipped to point from the
    # pad into the floor, i.e. down
    np.testing.assert_allclose(c.normals, np.tile([0.0, 0.0, -1.0], (len(c.forces_n), 1)), atol=1e-6)
    np.testing.assert_allclose(c.positions[:, 2], 0.0, atol=2e-3)


def test_no_selected_contacts_is_empty(resting):
    model, data = resting
    far = np.zeros(model.ngeom, dtype=bool)
    far[model.geom("far").id] = True
    c = pad_contacts(model, data, far, mujoco.MjData(model))
    assert c.positions.shape == (0, 3) and len(c.forces_n) == 0
    with pytest.raises(ValueError, match="selected must be"):
        pad_contacts(model, data, np.zeros(2, dtype=bool))
