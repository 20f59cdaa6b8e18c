"""Seeded procedural objects, for training diversity.

Two families:

* ``procedural``: box, cylinder, sphere, capsule, superquadric, mug (a cup with a handle),
  bowl and blob (the convex hull of random points). Every shape has a side between 25 and
  75 mm, so it fits the 2F-85's 85 mm opening, and is at most 180 mm long.
* ``procedural-wide``: cup, tumbler, can and slab bodies 80-130 mm across, wider than the
  opening less its margin (75 mm), so most of their surface is *not* graspable across the
  body: only a cup's wall at the rim, a can's height or a slab's thin side are. They teach a
  detector not to enclose what it cannot, as the novel 104 mm ``065-j_cups`` asks.

Shape ``i`` of seed ``s`` is generated from ``SeedSequence([s, i])`` (and the family)
alone, so a set is stable however many are asked.

A shape is the same prepared mesh on every CPU: numpy's CPU-specific SIMD code changes the
last bits of ``power`` and ``arccos`` here, which :func:`hggd_sim.objects.prepare.prepare_mesh`
removes by snapping to its grid. So no maker may branch on such bits: no point is kept or
dropped by comparing values that are equal in exact arithmetic
(``tests/test_objects_procedural_portable.py`` perturbs them).
"""

from __future__ import annotations

from functools import partial

import numpy as np
import trimesh

from hggd_sim.objects.source import ObjectSource

KINDS = ("box", "cylinder", "sphere", "capsule", "superquadric", "mug", "bowl", "blob")
WIDE_KINDS = ("cup", "tumbler", "can", "slab")
DEFAULT_COUNT = 40
DEFAULT_WIDE_COUNT = 24


def _box(rng: np.random.Generator) -> trimesh.Trimesh:
    size = [rng.uniform(0.025, 0.075), rng.uniform(0.03, 0.10), rng.uniform(0.04, 0.16)]
    return trimesh.creation.box(extents=rng.permutation(size))


def _cylinder(rng: np.random.Generator) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(
        radius=rng.uniform(0.0125, 0.0375), height=rng.uniform(0.04, 0.16), sections=32
    )


def _sphere(rng: np.random.Generator) -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=3, radius=rng.uniform(0.025, 0.0375))


def _capsule(rng: np.random.Generator) -> trimesh.Trimesh:
    return trimesh.creation.capsule(
        height=rng.uniform(0.03, 0.11), radius=rng.uniform(0.0125, 0.035), count=[24, 12]
    )


def _superquadric(rng: np.random.Generator) -> trimesh.Trimesh:
    """A convex superquadric (both exponents at most 1.6) mapped onto a UV sphere."""
    a, b, c = rng.uniform(0.0125, 0.0375), rng.uniform(0.015, 0.05), rng.uniform(0.02, 0.08)
    e1, e2 = rng.uniform(0.3, 1.6, size=2)
    sphere = trimesh.creation.uv_sphere(radius=1.0, count=[24, 24])
    d = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    xy = np.power(np.power(np.abs(d[:, 0] / a), 2 / e2) + np.power(np.abs(d[:, 1] / b), 2 / e2), e2 / e1)
    r = np.power(xy + np.power(np.abs(d[:, 2] / c), 2 / e1), -e1 / 2)
    return trimesh.Trimesh(d * r[:, None], sphere.faces, process=True)


def _revolve(profile: np.ndarray) -> trimesh.Trimesh:
    """A watertight solid of revolution about z from a closed (r, z) profile that starts and
    ends on the axis."""
    return trimesh.creation.revolve(profile, sections=40)


def _mug(rng: np.random.Generator) -> trimesh.Trimesh:
    radius, height = rng.uniform(0.028, 0.037), rng.uniform(0.07, 0.11)
    wall, base = rng.uniform(0.004, 0.007), 0.008
    profile = np.array(
        [
            [0, 0],
            [radius, 0],
            [radius, height],
            [radius - wall, height],
            [radius - wall, base],
            [0, base],
        ]
    )
    cup = _revolve(profile)
    handle_r = rng.uniform(0.02, 0.03)
    handle = trimesh.creation.torus(major_radius=handle_r, minor_radius=0.006)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([radius, 0, height / 2])
    return trimesh.boolean.union([cup, handle], engine="manifold")


def _bowl(rng: np.random.Generator) -> trimesh.Trimesh:
    """A spherical-cap shell, shallow enough that its rim is a graspable wall.

    Both arcs end at the rim height ``depth`` (the inner sphere reaches it, as depth > wall),
    so the flat rim runs from the outer arc's end to the inner arc's. No point is chosen by
    comparing heights that are equal in exact arithmetic: such a test is decided by the last
    bit of ``arccos``, which differs between CPUs."""
    outer, wall = rng.uniform(0.045, 0.07), rng.uniform(0.005, 0.008)
    depth = rng.uniform(0.035, 0.05)
    ang = np.linspace(np.arccos((outer - depth) / outer), 0.0, 12)
    out = np.stack([outer * np.sin(ang), outer - outer * np.cos(ang)], 1)[::-1]
    inner = outer - wall
    ang_in = np.linspace(0.0, np.arccos(np.clip((outer - depth) / inner, -1, 1)), 12)
    inn = np.stack([inner * np.sin(ang_in), outer - inner * np.cos(ang_in)], 1)
    z_top = out[-1, 1]
    profile = np.vstack([[0, 0], out[1:], [inn[-1, 0], z_top], inn[::-1][:-1], [0, inn[0, 1]]])
    return _revolve(profile)


def _blob(rng: np.random.Generator) -> trimesh.Trimesh:
    axes = np.array([rng.uniform(0.0125, 0.035), rng.uniform(0.02, 0.05), rng.uniform(0.025, 0.07)])
    d = rng.normal(size=(int(rng.integers(12, 40)), 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    points = d * axes * rng.uniform(0.8, 1.0, size=(len(d), 1))
    return trimesh.convex.convex_hull(points)


def _open_cup(rng: np.random.Generator, base_r: tuple, rim_r: tuple, height: tuple) -> trimesh.Trimesh:
    """A handle-less cup whose wall tapers from the base radius out to the rim radius."""
    rb = rng.uniform(*base_r)
    rr = max(rb, rng.uniform(*rim_r))
    h, wall, floor = rng.uniform(*height), rng.uniform(0.003, 0.005), 0.006
    inner_floor = rb - wall + (rr - rb) * floor / h
    profile = np.array([[0, 0], [rb, 0], [rr, h], [rr - wall, h], [inner_floor, floor], [0, floor]])
    return _revolve(profile)


def _wide_cup(rng: np.random.Generator) -> trimesh.Trimesh:
    """80-94 mm at the base, up to 110 mm at the rim (a 065-j-like cup)."""
    return _open_cup(rng, (0.040, 0.047), (0.043, 0.055), (0.06, 0.11))


def _tumbler(rng: np.random.Generator) -> trimesh.Trimesh:
    """A narrow 60-74 mm base flaring to an 86-106 mm rim."""
    return _open_cup(rng, (0.030, 0.037), (0.043, 0.053), (0.08, 0.12))


def _can(rng: np.random.Generator) -> trimesh.Trimesh:
    """A solid drum 82-110 mm across, graspable across its height when that is short."""
    return trimesh.creation.cylinder(
        radius=rng.uniform(0.041, 0.055), height=rng.uniform(0.04, 0.13), sections=40
    )


def _slab(rng: np.random.Generator) -> trimesh.Trimesh:
    """Two sides 80-130 mm and one 25-70 mm: graspable across the thin side only."""
    size = [rng.uniform(0.08, 0.13), rng.uniform(0.08, 0.13), rng.uniform(0.025, 0.07)]
    return trimesh.creation.box(extents=rng.permutation(size))


_MAKERS = {
    "box": _box,
    "cylinder": _cylinder,
    "sphere": _sphere,
    "capsule": _capsule,
    "superquadric": _superquadric,
    "mug": _mug,
    "bowl": _bowl,
    "blob": _blob,
    "cup": _wide_cup,
    "tumbler": _tumbler,
    "can": _can,
    "slab": _slab,
}

#: family -> (its kinds, its set name, its object-name prefix, its default count, the
#: entropy appended to its seed sequences: none for the first family, so its shapes stay)
FAMILIES = {
    "graspable": (KINDS, "procedural", "proc", DEFAULT_COUNT, ()),
    "wide": (WIDE_KINDS, "procedural-wide", "wide", DEFAULT_WIDE_COUNT, (1,)),
}


def _generate(seed: int, index: int, kind: str, family: str = "graspable") -> trimesh.Trimesh:
    tag = FAMILIES[family][4]
    return _MAKERS[kind](np.random.default_rng(np.random.SeedSequence([seed, index, 1, *tag])))


def shape_kind(seed: int, index: int, family: str = "graspable") -> str:
    """Kinds cycle, in an order shuffled per block of len(kinds) by the seed."""
    kinds, tag = FAMILIES[family][0], FAMILIES[family][4]
    block = np.random.default_rng(np.random.SeedSequence([seed, index // len(kinds), 0, *tag]))
    return kinds[block.permutation(len(kinds))[index % len(kinds)]]


def procedural_sources(
    count: int | None = None, seed: int = 0, family: str = "graspable"
) -> list[ObjectSource]:
    """``count`` shapes of ``family`` (``graspable`` or ``wide``); count None: the default."""
    _, base, prefix, default, _ = FAMILIES[family]
    count = default if count is None else count
    set_name = base if (count, seed) == (default, 0) else f"{base}:{count}?seed={seed}"
    sources = []
    for i in range(count):
        kind = shape_kind(seed, i, family)
        make = partial(_generate, seed, i, kind, family)
        sources.append(ObjectSource(f"{prefix}_{i:03d}_{kind}", set_name, generate=make))
    return sources
