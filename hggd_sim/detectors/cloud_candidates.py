"""Grasp candidates on an observed cloud: a closing axis along a seed's normal, the jaw profile.

For a seed point p with camera-facing normal n (a flat spot: edges have no normal), the
closing axis is y = -n (into the object) and the approach x is perpendicular to it. In
the seed frame (origin p, axes x, y, z = x cross y) the jaws sweep the slab
|z| <= pad height / 2. The cloud points in the slab with -gap/2 <= y <= max width, sorted
by y, form runs separated by gaps wider than ``gap_m``; the first run (it holds the seed)
is the object between the jaws. Two passes over those points:

1. depth: over the slab from ``top_search_m`` above the seed to the fingertips, the
   highest point of the first run (the smallest x) is the object's top between the jaws;
   the grasp centre goes ``depth_offset_m`` below it (so a seed low on a tall side still
   gives a grasp near the top, where the palm stays clear);
2. profile: the points beside the pads at that depth (x within the pads' length behind
   the open fingertips); their first run's ends are the near and far contacts and its
   length the extent. The far end counts as the object's boundary only where some of its
   points do not face the near jaw (a cap such as a box top seen to its far edge, or the
   far wall itself); a run made of the near surface alone (a curved or tilted wall seen
   face-on) says nothing about the object's thickness and is dropped.

The quality rule is in :mod:`hggd_sim.detectors.antipodal`; it is scaled by the support,
the share of PAD_BINS bands across the pads' height that hold object points (a pad half
over an edge gets half). Shapes: S seeds, A approaches each, C = S * A candidates; (seed,
neighbour point) pairs are flattened, so no Python loop runs per candidate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hggd_sim.detectors.cloud import ObservedCloud
from hggd_sim.detectors.filters import ExecutionLimits
from hggd_sim.errors import ConfigError
from hggd_sim.grasp.gripper import GripperModel
from hggd_sim.grasp.mesh_antipodal import score_from_mu

#: Least free room left between the extent and the fully open jaws, metres.
MIN_JAW_CLEARANCE_M = 0.005
#: Points at the far end not facing the near jaw needed to take that end as the boundary.
MIN_BOUNDARY_POINTS = 2
#: Bands across the pads' height for the support factor of the quality.
PAD_BINS = 4


@dataclass(frozen=True)
class CandidateSettings:
    """How candidates are formed and scored on the cloud.

    Attributes:
        n_seeds: contact points drawn per call.
        n_approach: approaches per seed, about its closing axis.
        approach_step_deg: angle between neighbouring approaches, degrees.
        depth_offset_m: the grasp centre lies this far below the object's top between the
            jaws, along the approach.
        top_search_m: how far above the seed (against the approach) that top is looked for.
        width_margin_m: grasp width = extent + this (at most 85 mm).
        gap_m: a gap along the closing axis wider than this ends the object.
        contact_band_m: points within this of an end of the extent are its contact.
        facing_cos: a point faces a jaw when cos(normal, towards that jaw) exceeds this.
        max_curvature: seeds and contact points must be flatter than this surface variation
            (see :class:`hggd_sim.detectors.cloud.SurfaceEstimate`): edges have no normal.
        min_extent_m: thinner extents (one surface seen, nothing behind) are dropped.
        hidden_far_weight: quality factor when the far contact is hidden from the camera.
    """

    n_seeds: int = 400
    n_approach: int = 5
    approach_step_deg: float = 15.0
    depth_offset_m: float = 0.02
    top_search_m: float = 0.08
    width_margin_m: float = 0.01
    gap_m: float = 0.01
    contact_band_m: float = 0.004
    facing_cos: float = 0.25
    max_curvature: float = 0.02
    min_extent_m: float = 0.005
    hidden_far_weight: float = 0.6

    def validate(self) -> None:
        for name in ("n_seeds", "n_approach"):
            if getattr(self, name) < 1:
                raise ConfigError("", name, "must be at least 1")
        for name in ("gap_m", "contact_band_m", "width_margin_m", "top_search_m"):
            if getattr(self, name) <= 0.0:
                raise ConfigError("", name, "must be positive")
        if not 0.0 <= self.hidden_far_weight <= 1.0:
            raise ConfigError("", "hidden_far_weight", "must be in [0, 1]")


@dataclass(frozen=True)
class CloudCandidates:
    """C grasp candidates (unfiltered, unranked).

    Attributes:
        T_world_grasp: (C, 4, 4) grasp frames, world.
        width_m: (C,) jaw openings, metres.
        extent_m: (C,) the object's extent between the contacts, metres.
        quality: (C,) antipodal quality in [0, 1] (0: no valid contact pair).
    """

    T_world_grasp: np.ndarray
    width_m: np.ndarray
    extent_m: np.ndarray
    quality: np.ndarray


def _seed_frames(normals: np.ndarray, settings: CandidateSettings, rng: np.random.Generator):
    """Closing axes y (S, 3), the most downward approach x0 (S, 3), z0 = x0 x y, angles (S, A).

    Approach k of seed i is ``cos(phi) x0 - sin(phi) z0`` and its z axis
    ``cos(phi) z0 + sin(phi) x0`` (a rotation about y).
    """
    y = -normals
    x0 = np.array([0.0, 0.0, -1.0]) + y[:, 2:3] * y  # straight down, made perpendicular to y
    x0 /= np.linalg.norm(x0, axis=1, keepdims=True)
    z0 = np.cross(x0, y)
    step = np.radians(settings.approach_step_deg)
    phi = (np.arange(settings.n_approach) - 0.5 * (settings.n_approach - 1)) * step
    phi = phi + rng.uniform(-0.5 * step, 0.5 * step, (len(y), 1))
    return y, x0, z0, phi


def cloud_candidates(
    cloud: ObservedCloud,
    settings: CandidateSettings,
    limits: ExecutionLimits,
    gripper: GripperModel,
    rng: np.random.Generator,
) -> CloudCandidates:
    """Candidates from ``n_seeds`` random seeds of ``cloud`` for ``gripper``'s pads and stroke
    (see the module docstring)."""
    s = settings
    empty = CloudCandidates(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0), np.zeros(0))
    # Seeds whose normal allows an approach within the cone: arcsin(|n_z|) <= the cone.
    # ... and flat enough for their normal to mean something (no edges).
    cone_ok = np.abs(cloud.normals[:, 2]) <= np.sin(np.radians(limits.max_approach_deg))
    eligible = np.flatnonzero(cone_ok & (cloud.curvature <= s.max_curvature))
    if len(eligible) == 0:
        return empty
    seeds = rng.choice(eligible, size=min(s.n_seeds, len(eligible)), replace=False)
    p = cloud.points[seeds]
    y, x0, z0, phi = _seed_frames(cloud.normals[seeds], s, rng)
    n_seed, n_app = phi.shape
    n_cand = n_seed * n_app  # candidate c = seed * n_app + approach
    cos, sin = np.cos(phi), np.sin(phi)
    x_c = (cos[..., None] * x0[:, None] - sin[..., None] * z0[:, None]).reshape(-1, 3)
    y_c, p_c = np.repeat(y, n_app, axis=0), np.repeat(p, n_app, axis=0)
    tip = float(gripper.fingertip_x_m(gripper.max_width_m))
    half_h = 0.5 * gripper.pad_size_m[2]
    x_bottom = s.depth_offset_m + tip  # the deepest the fingertips go: the seed is the top
    reach_xz = np.hypot(max(s.top_search_m, x_bottom), half_h)

    # Flattened (seed, point) pairs within reach and in the slab of each approach, in the
    # seed frame (qx along the approach, qy along the closing axis), sorted by (cand, qy).
    near = cloud.tree.query_ball_point(p, np.hypot(gripper.max_width_m, reach_xz), return_sorted=False)
    counts = np.fromiter((len(a) for a in near), dtype=np.int64, count=n_seed)
    pair_seed = np.repeat(np.arange(n_seed), counts)
    pt = np.concatenate([np.asarray(a, dtype=np.int64) for a in near])
    d = cloud.points[pt] - p[pair_seed]
    qy = np.einsum("pi,pi->p", d, y[pair_seed])
    lateral = np.linalg.norm(d - qy[:, None] * y[pair_seed], axis=1)
    keep = (qy >= -0.5 * s.gap_m) & (qy <= gripper.max_width_m) & (lateral <= reach_xz)
    pair_seed, pt, d, qy = pair_seed[keep], pt[keep], d[keep], qy[keep]
    a = np.einsum("pi,pi->p", d, x0[pair_seed])[:, None]  # (P, 1)
    b = np.einsum("pi,pi->p", d, z0[pair_seed])[:, None]
    qx_all = cos[pair_seed] * a - sin[pair_seed] * b  # (P, A)
    qz_all = cos[pair_seed] * b + sin[pair_seed] * a
    pair, app = np.nonzero((np.abs(qz_all) <= half_h) & (qx_all >= -s.top_search_m) & (qx_all <= x_bottom))
    cand, pt, qy = pair_seed[pair] * n_app + app, pt[pair], qy[pair]
    qx, qz = qx_all[pair, app], qz_all[pair, app]
    order = np.lexsort((qy, cand))
    cand, pt, qx, qy, qz = cand[order], pt[order], qx[order], qy[order], qz[order]
    if len(cand) == 0:
        return empty

    # Pass 1: the object's top between the jaws (the seed is in the first run, so <= 0);
    # the grasp centre goes depth_offset below it.
    run = _first_run(cand, qy, s.gap_m)
    firsts = _group_starts(cand[run])
    depth = np.full(n_cand, np.nan)
    depth[cand[run][firsts]] = np.minimum.reduceat(qx[run], firsts) + s.depth_offset_m
    # Pass 2: the points beside the pads at that depth; their first run is the object.
    x_pad = qx - depth[cand]
    pads = (x_pad >= tip - gripper.pad_size_m[0]) & (x_pad <= tip)
    cand, pt, qy, qz = cand[pads], pt[pads], qy[pads], qz[pads]
    if len(cand) == 0:
        return empty
    run = _first_run(cand, qy, s.gap_m)
    cand, pt, qy, qz = cand[run], pt[run], qy[run], qz[run]
    firsts = _group_starts(cand)
    lasts = np.r_[firsts[1:] - 1, len(cand) - 1]
    y_near, y_far = np.full(n_cand, np.nan), np.full(n_cand, np.nan)
    y_near[cand[firsts]], y_far[cand[firsts]] = qy[firsts], qy[lasts]
    extent = y_far - y_near

    # Contact quality at each end: mean angle to the normals that face that jaw.
    dot = np.einsum("pi,pi->p", cloud.normals[pt], y_c[cand])
    flat = cloud.curvature[pt] <= s.max_curvature
    near_pts = (qy <= y_near[cand] + s.contact_band_m) & (-dot > s.facing_cos) & flat
    far_band = qy >= y_far[cand] - s.contact_band_m
    far_pts = far_band & (dot > s.facing_cos) & flat
    # The far end is a boundary only if some of its points do not face the near jaw:
    # otherwise the extent is just the thickness of the near surface in the sweep.
    boundary = np.bincount(cand[far_band & (-dot <= s.facing_cos)], minlength=n_cand) >= MIN_BOUNDARY_POINTS
    # Support: the share of the pads' height (PAD_BINS bands along z) that the object fills.
    band = np.clip(((qz + half_h) / (2.0 * half_h) * PAD_BINS).astype(np.int64), 0, PAD_BINS - 1)
    filled = np.bincount(np.unique(cand * PAD_BINS + band) // PAD_BINS, minlength=n_cand)
    support = filled / PAD_BINS
    mu_near = _mu(_mean_per(cand, -dot, near_pts, n_cand))
    mu_far = _mu(_mean_per(cand, dot, far_pts, n_cand))

    with np.errstate(invalid="ignore"):
        center = p_c + depth[:, None] * x_c + 0.5 * (y_near + y_far)[:, None] * y_c
        far_point = p_c + depth[:, None] * x_c + y_far[:, None] * y_c
        hidden = np.einsum("ci,ci->c", cloud.camera_position - far_point, y_c) < 0.0
        quality = (
            np.where(
                np.isfinite(mu_far),
                score_from_mu(np.maximum(mu_near, mu_far)),
                np.where(hidden, s.hidden_far_weight * score_from_mu(mu_near), 0.0),
            )
            * support
        )
        fits = (extent >= s.min_extent_m) & (extent <= gripper.max_width_m - MIN_JAW_CLEARANCE_M)
    idx = np.flatnonzero(fits & boundary & np.isfinite(mu_near))
    T = np.zeros((len(idx), 4, 4))
    T[:, :3, 0], T[:, :3, 1] = x_c[idx], y_c[idx]
    T[:, :3, 2] = np.cross(x_c[idx], y_c[idx])
    T[:, :3, 3], T[:, 3, 3] = center[idx], 1.0
    width = np.minimum(extent[idx] + s.width_margin_m, gripper.max_width_m)
    return CloudCandidates(T, width, extent[idx], quality[idx])


def _group_starts(group: np.ndarray) -> np.ndarray:
    """Indices where a new group starts in a sorted group array."""
    return np.flatnonzero(np.r_[True, group[1:] != group[:-1]]) if len(group) else np.zeros(0, int)


def _first_run(group: np.ndarray, value: np.ndarray, gap: float) -> np.ndarray:
    """(P,) bool, entries before the first jump wider than ``gap`` within their group.

    ``group`` and ``value`` are sorted by (group, value).
    """
    first = np.zeros(len(group), dtype=bool)
    first[_group_starts(group)] = True
    jump = np.zeros(len(group), dtype=bool)
    jump[1:] = (np.diff(value) > gap) & ~first[1:]
    jumps = np.cumsum(jump)
    start = np.maximum.accumulate(np.where(first, np.arange(len(group)), 0))
    return jumps == jumps[start]


def _mean_per(group: np.ndarray, values: np.ndarray, mask: np.ndarray, n: int) -> np.ndarray:
    """(n,) mean of ``values[mask]`` per group, nan for groups without any."""
    total = np.bincount(group[mask], weights=values[mask], minlength=n)
    count = np.bincount(group[mask], minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def _mu(cos_angle: np.ndarray) -> np.ndarray:
    """(n,) tan(arccos(cos)), nan where cos is nan (no contact points)."""
    c = np.clip(cos_angle, 1e-9, 1.0)
    return np.where(np.isnan(cos_angle), np.nan, np.sqrt(1.0 - c**2) / c)
