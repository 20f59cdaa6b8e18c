"""Antipodal grasps on a triangle mesh: sampling, and the force-closure score of any grasp.

Quality (GraspNet-style, continuous): a parallel-jaw grasp pushes along its closing line
at two contacts. With unit outward contact normals n+ (the contact met by the +y pad) and
n- (met by the -y pad) and closing axis y, the angles between each pad's push and the
inward contact normal are

    a+ = angle(y, n+),    a- = angle(-y, n-),

and the grasp is antipodal (force closure with two soft-finger contacts) for every friction
coefficient mu >= mu_min = tan(max(a+, a-)) (infinite when that angle reaches 90 degrees).
The score is ``clip(1.1 - mu_min, 0, 1)``: 1 for mu_min <= 0.1, 0.1 for a 45 degree
contact, 0 at mu_min >= 1.1 and for a grasp that holds no object. GraspNet-1Billion uses the
same ``1.1 - mu`` on a grid of mu in {0.1, ..., 1.0}; this is its continuous form.

Sampling keeps pairs with mu_min <= ``friction_mu``, 0.4 by default: below the 0.6-0.7
friction of the simulated 2F-85 pads (pad-object contacts use the pad's friction, as the pads
have priority), so labels keep a margin for pose and width errors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.gripper_collision import HullSet, gripper_hull_collisions
from hggd_sim.grasp.raycast import SegmentCaster

#: Bumped whenever the sampler's output changes for the same inputs, so caches keyed on
#: it (``hggd_sim.labels.object_grasps``) never serve grasps of an older sampler.
SAMPLER_VERSION = 2
DEFAULT_FRICTION_MU = 0.4
_SURFACE_EPS_M = 1e-5  # rays start this far inside the surface they leave


@dataclass(frozen=True)
class AntipodalConfig:
    """Parameters of :func:`sample_antipodal_grasps`.

    Attributes:
        n_surface_points: surface points sampled (area-weighted), one ray each.
        friction_mu: keep pairs with mu_min <= this.
        n_approach: approach directions per contact pair, evenly spaced about the closing
            axis (with a random phase per pair).
        max_width_m: the largest contact distance kept (the default is the 2F-85's stroke;
            it should not exceed the gripper's).
        width_margin_m: grasp width = contact distance + this (clipped to max_width_m), so
            each pad starts half of it clear of its contact.
        min_contact_distance_m: thinner pairs are dropped (numerical self-hits).
        check_open_gripper: also reject grasps whose fully open gripper (max_width_m)
            collides with the object, as the gripper approaches open.
    """

    n_surface_points: int = 1000
    friction_mu: float = DEFAULT_FRICTION_MU
    n_approach: int = 12
    max_width_m: float = 0.085
    width_margin_m: float = 0.01
    min_contact_distance_m: float = 0.002
    check_open_gripper: bool = True


@dataclass(frozen=True)
class AntipodalGrasps:
    """Sampled grasps with their contacts, in the mesh frame.

    Attributes:
        grasps: the grasps, best first; ``T_world_grasp`` holds mesh-frame poses, the score
            is ``clip(1.1 - mu_min, 0, 1)``.
        mu_min: (N,) smallest friction coefficient at which each grasp is antipodal.
        contacts: (N, 2, 3) the contact met by the +y pad, then the one met by the -y pad.
    """

    grasps: Grasps
    mu_min: np.ndarray
    contacts: np.ndarray

    def __len__(self) -> int:
        return len(self.grasps)


@dataclass(frozen=True)
class AntipodalScore:
    """Force-closure score of given grasps (see the module docstring).

    Attributes:
        score: (N,) in [0, 1]; 0 where ``held`` is False.
        mu_min: (N,) inf where ``held`` is False.
        held: (N,) bool, both pads meet the mesh's outside within the opening.
        contacts: (N, 2, 3) contacts of the +y and -y pads (nan where not held).
    """

    score: np.ndarray
    mu_min: np.ndarray
    held: np.ndarray
    contacts: np.ndarray


def mu_min_from_normals(closing: np.ndarray, normal_pos: np.ndarray, normal_neg: np.ndarray) -> np.ndarray:
    """(N,) mu_min = tan(max(angle(y, n+), angle(-y, n-))); inf at 90 degrees or more.

    Args:
        closing: (N, 3) unit closing axes y.
        normal_pos: (N, 3) unit outward normal at the contact of the +y pad.
        normal_neg: (N, 3) unit outward normal at the contact of the -y pad.
    """
    cos_pos = np.einsum("ij,ij->i", closing, normal_pos)
    cos_neg = -np.einsum("ij,ij->i", closing, normal_neg)
    angle = np.arccos(np.clip(np.minimum(cos_pos, cos_neg), -1.0, 1.0))
    with np.errstate(over="ignore"):
        return np.where(angle < 0.5 * np.pi - 1e-9, np.tan(angle), np.inf)


def score_from_mu(mu_min: np.ndarray) -> np.ndarray:
    """(N,) the GraspNet-style quality ``clip(1.1 - mu_min, 0, 1)``."""
    return np.clip(1.1 - np.asarray(mu_min, dtype=np.float64), 0.0, 1.0)


def antipodal_scores(
    mesh: trimesh.Trimesh | SegmentCaster, T_mesh_grasp: np.ndarray, width_m: np.ndarray | float
) -> AntipodalScore:
    """Score arbitrary grasps against one mesh (the "antipodal score" metric).

    Each pad is swept along the closing line from its open position (centre +- width/2 y)
    towards the other pad; its contact is the first surface it meets there. A grasp holds
    the object when both pads meet an outside-facing surface and the contacts are in order
    (a pad that starts inside the object, or a line that misses it, scores 0).

    Args:
        mesh: the object mesh (or a prepared caster for it), in its own frame.
        T_mesh_grasp: (N, 4, 4) grasps in the mesh frame.
        width_m: (N,) or scalar jaw openings, metres.
    """
    caster = mesh if isinstance(mesh, SegmentCaster) else SegmentCaster(mesh)
    T = np.asarray(T_mesh_grasp, dtype=np.float64).reshape(-1, 4, 4)
    n = len(T)
    width = np.broadcast_to(np.asarray(width_m, dtype=np.float64), (n,))
    center, y = T[:, :3, 3], T[:, :3, 1]
    both = caster.first_hits(
        np.concatenate([center + 0.5 * width[:, None] * y, center - 0.5 * width[:, None] * y]),
        np.concatenate([-y, y]),
        np.concatenate([width, width]),
    )
    pos = slice(0, n)
    neg = slice(n, 2 * n)
    with np.errstate(invalid="ignore"):
        held = (
            both.hit[pos]
            & both.hit[neg]
            & (both.t[pos] + both.t[neg] <= width + 1e-9)
            & (np.einsum("ij,ij->i", both.normal[pos], y) > 0.0)
            & (np.einsum("ij,ij->i", both.normal[neg], y) < 0.0)
        )
    mu = np.full(n, np.inf)
    mu[held] = mu_min_from_normals(y[held], both.normal[pos][held], both.normal[neg][held])
    contacts = np.stack([both.point[pos], both.point[neg]], axis=1)
    contacts[~held] = np.nan
    return AntipodalScore(score_from_mu(mu), mu, held, contacts)


def sample_antipodal_grasps(
    mesh: trimesh.Trimesh,
    hulls: HullSet | Sequence[np.ndarray],
    rng: np.random.Generator,
    config: AntipodalConfig = AntipodalConfig(),
    *,
    gripper: GripperModel,
) -> AntipodalGrasps:
    """Sample grasps on one object that are antipodal and free of collision for ``gripper``.

    Steps: sample surface points with their face normals; cast a ray from each along the
    inward normal to the first surface it leaves through (the opposite contact), and also
    take the farthest surface on that line within the opening (enclosing a cup or a ring
    whole, where the first exit is only the inner wall); keep pairs
    with both friction-cone angles within ``friction_mu`` and a distance within the
    opening; around each pair's closing line place ``n_approach`` grasps at the contact
    midpoint; drop those whose 2F-85 boxes (at the grasp width, and fully open if
    ``check_open_gripper``) touch the object's hulls.

    Args:
        mesh: the object, in its own frame, metres, outward-facing normals.
        hulls: the object's convex pieces in the same frame (its convex decomposition, or
            ``[mesh.convex_hull.vertices]`` for a convex object).
        rng: the only source of randomness.
        config: sampling parameters.

    Returns:
        AntipodalGrasps in the mesh frame, best first.
    """
    caster = SegmentCaster(mesh)
    points, faces = trimesh.sample.sample_surface(mesh, config.n_surface_points, seed=rng)
    normals = np.asarray(mesh.face_normals)[faces]
    hits = caster.first_hits(
        points - _SURFACE_EPS_M * normals, -normals, config.max_width_m, min_t=_SURFACE_EPS_M
    )
    dist = hits.t + _SURFACE_EPS_M
    ok = hits.hit & (dist >= config.min_contact_distance_m) & (dist <= config.max_width_m)
    p, q, n_p, n_q, dist = points[ok], hits.point[ok], normals[ok], hits.normal[ok], dist[ok]
    # Enclosing pairs: the farthest surface along the same line within the opening, found by
    # casting back from beyond it. Across a cup or a ring the first exit is the inner wall;
    # the far outer wall gives the grasp around the whole object.
    reach = config.max_width_m
    back = caster.first_hits(points - reach * normals, normals, reach - _SURFACE_EPS_M)
    far = back.hit & (reach - back.t > hits.t + _SURFACE_EPS_M + config.min_contact_distance_m)
    far_dist = reach - back.t
    if far.any():
        p = np.concatenate([p, points[far]])
        q = np.concatenate([q, back.point[far]])
        n_p = np.concatenate([n_p, normals[far]])
        n_q = np.concatenate([n_q, back.normal[far]])
        dist = np.concatenate([dist, far_dist[far]])
    closing = (q - p) / np.linalg.norm(q - p, axis=1, keepdims=True)
    # Closing y points from p to q: the +y pad meets q, the -y pad meets p.
    mu = mu_min_from_normals(closing, n_q, n_p)
    keep = mu <= config.friction_mu
    p, q, closing, mu, dist = p[keep], q[keep], closing[keep], mu[keep], dist[keep]

    n_pairs, k = len(p), config.n_approach
    phase = rng.uniform(0.0, 2.0 * np.pi / k, n_pairs)
    phi = (phase[:, None] + 2.0 * np.pi * np.arange(k) / k).ravel()
    u, v = _orthonormal_basis(closing)
    u, v, y = (np.repeat(a, k, axis=0) for a in (u, v, closing))
    x = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
    T = np.zeros((n_pairs * k, 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, y, np.cross(x, y)
    T[:, :3, 3] = np.repeat(0.5 * (p + q), k, axis=0)
    T[:, 3, 3] = 1.0
    width = np.repeat(np.minimum(dist + config.width_margin_m, config.max_width_m), k)
    mu, contacts = np.repeat(mu, k), np.repeat(np.stack([q, p], axis=1), k, axis=0)

    hull_set = hulls if isinstance(hulls, HullSet) else HullSet.from_vertices(hulls)
    free = gripper_hull_collisions(T, width, hull_set, gripper=gripper).collision_free
    if config.check_open_gripper:
        idx = np.flatnonzero(free)
        free[idx] = gripper_hull_collisions(
            T[idx], width[idx], hull_set, opening_m=config.max_width_m, gripper=gripper
        ).collision_free
    T, width, mu, contacts = T[free], width[free], mu[free], contacts[free]
    order = np.argsort(mu, kind="stable")
    grasps = Grasps(T[order], width[order], score_from_mu(mu[order]))
    return AntipodalGrasps(grasps, mu[order], contacts[order])


def _orthonormal_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two (N, 3) unit vectors u, v with (u, v, axis) right-handed and orthonormal."""
    helper = np.where(np.abs(axis[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(axis, u)
