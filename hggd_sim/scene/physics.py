"""Solver and contact settings that let the 2F-85 hold objects.

These live on the top spec: MuJoCo does not pass an attached child's options on.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco


@dataclass(frozen=True)
class PhysicsOptions:
    """Simulation settings of a scene.

    Attributes:
        timestep_s: integration step in seconds.
        impratio: frictional-to-normal impedance ratio; the 2F-85 model expects 10.
        object_solref: (timeconst s, dampratio) of object contacts.
        noslip_iterations: extra no-slip solver iterations (0 = off).
    """

    timestep_s: float = 0.002
    impratio: float = 10.0
    object_solref: tuple[float, float] = (0.004, 1.0)
    noslip_iterations: int = 0


def apply_contact_options(spec: mujoco.MjSpec, options: PhysicsOptions) -> None:
    """Elliptic friction cones, implicitfast integration and the given solver settings."""
    spec.option.timestep = options.timestep_s
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = options.impratio
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.noslip_iterations = options.noslip_iterations
