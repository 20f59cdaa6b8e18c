"""The contacts of chosen geoms (the finger pads) and their normal forces, for recordings.

MuJoCo's control callback runs before the constraint solver of its step, so the contact
forces of the live state are not computed yet there. :func:`pad_contacts` evaluates them on
a scratch copy of the state (``mj_forward``), which leaves the simulation untouched.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np


class Contacts(NamedTuple):
    """K contacts: positions (K, 3) world metres, unit normals (K, 3) pointing from the
    selected geom into the other one, normal forces (K,) newtons (>= 0)."""

    positions: np.ndarray
    normals: np.ndarray
    forces_n: np.ndarray

    @staticmethod
    def empty() -> Contacts:
        return Contacts(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))


def copy_state(model: mujoco.MjModel, src: mujoco.MjData, dst: mujoco.MjData) -> None:
    """Copy the full physics state (and the controls, the solver warm start) of ``src`` into ``dst``."""
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, src, state, spec)
    mujoco.mj_setState(model, dst, state, spec)
    dst.qacc_warmstart[:] = src.qacc_warmstart


def pad_contacts(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    selected: np.ndarray,
    scratch: mujoco.MjData | None = None,
    other: np.ndarray | None = None,
) -> Contacts:
    """Contacts between a ``selected`` geom and an ``other`` geom, and their normal forces.

    Args:
        selected: (ngeom,) bool, e.g. the finger pads.
        scratch: an MjData of ``model`` to evaluate the state on (see the module docstring);
            None evaluates on ``data`` itself, which must then be forwarded.
        other: (ngeom,) bool, the geoms counted on the other side (default: all but ``selected``).
    """
    selected = np.asarray(selected, dtype=bool)
    if selected.shape != (model.ngeom,):
        raise ValueError(f"selected must be ({model.ngeom},) bool, got shape {selected.shape}")
    other = ~selected if other is None else np.asarray(other, dtype=bool)
    d = data
    if scratch is not None:
        copy_state(model, data, scratch)
        mujoco.mj_forward(model, scratch)
        d = scratch
    if d.ncon == 0:
        return Contacts.empty()
    g1, g2 = d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]
    first = selected[g1] & other[g2]
    second = selected[g2] & other[g1]
    rows = np.flatnonzero((first | second) & (d.contact.efc_address[: d.ncon] >= 0))
    if len(rows) == 0:
        return Contacts.empty()
    wrench = np.zeros(6)
    forces = np.empty(len(rows))
    for k, i in enumerate(rows):
        mujoco.mj_contactForce(model, d, int(i), wrench)
        forces[k] = max(wrench[0], 0.0)
    # The contact frame's first row is the normal, from geom1 towards geom2.
    normals = d.contact.frame[rows, :3].copy()
    normals[second[rows]] *= -1.0
    return Contacts(d.contact.pos[rows].copy(), normals, forces)
