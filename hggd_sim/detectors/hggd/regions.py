"""NMG's region aggregation, on the CPU in NumPy/SciPy: centres, local regions, fusion indices.

From the GHM outputs of one image:

1. :func:`select_centres`: sigmoid heatmap, Gaussian blur, the best pixel of each 8x8 cell,
   the ``k_center`` best cells whose heat exceeds a threshold, each with its cell's best
   theta class decoded to (theta, depth shift, width px); a centre within ``reject_px``
   and ``reject_theta_deg`` of a better one is dropped;
2. :func:`lift_centres`: each centre back-projected at observed depth + predicted shift,
   and its base frame R0 (approach along the camera ray, closing along theta in the image:
   :func:`hggd_sim.grasp.codec.decode` with gamma = beta = 0);
3. :func:`gather_regions`: the scene cloud (valid pixels, randomly subsampled) within the
   predicted metric width of each centre, regions of at most ``min_region_points`` dropped,
   farthest-point sampled (``fpsample``) to ``group_points`` (drawn with repetition when
   fewer), expressed in the centre's R0 frame; and for each point the ``fusion_neighbours``
   nearest cells of the 1/8 grid (by the 3-D position of each cell's centre pixel), whose
   GHM features NMG max-pools (semantic-to-point fusion).

All frames here are the camera's (OpenCV axes).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import fpsample
import numpy as np
from scipy.spatial import cKDTree

from hggd_sim.detectors.hggd.model_config import InferenceConfig, ModelConfig
from hggd_sim.grasp.codec import GraspTuples, decode


@dataclass(frozen=True)
class Centres:
    """M grasp centres in the image with their 2-D grasp attributes.

    Attributes:
        u, v: (M,) pixel column and row (integers as floats).
        theta: (M,) in-image closing angle, radians in [-pi/2, pi/2).
        depth_shift_m: (M,) centre depth minus the observed depth, metres.
        width_px: (M,) jaw width in pixels at 640-px scale.
        heat: (M,) blurred heatmap value (the centre's confidence).
    """

    u: np.ndarray
    v: np.ndarray
    theta: np.ndarray
    depth_shift_m: np.ndarray
    width_px: np.ndarray
    heat: np.ndarray

    def __len__(self) -> int:
        return len(self.u)

    def __getitem__(self, index) -> Centres:
        return Centres(*(getattr(self, f)[index] for f in self.__dataclass_fields__))

    @staticmethod
    def empty() -> Centres:
        return Centres(*(np.zeros(0) for _ in Centres.__dataclass_fields__))

    @staticmethod
    def concatenate(parts: list[Centres]) -> Centres:
        return Centres(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in Centres.__dataclass_fields__)
        )


def decode_grid(
    theta_cls: np.ndarray,
    theta_offset: np.ndarray,
    depth_offset: np.ndarray,
    width_offset: np.ndarray,
    config: ModelConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per cell, the best theta class decoded (hggd-facts.md, "Decoding").

    Args: the four (k_a, rows, cols) grid head outputs (class logits, raw offsets).

    Returns:
        theta (rad), depth_shift_m, width_px and the best class's logit, each (rows, cols).
    """
    k = config.theta_bins
    best = np.argmax(theta_cls, axis=0)
    take = lambda a: np.take_along_axis(a, best[None], axis=0)[0]  # noqa: E731
    theta = (np.pi / k) * (best + np.clip(take(theta_offset), -0.5, 0.5) + 0.5) - np.pi / 2.0
    depth = config.depth_scale_m * np.clip(take(depth_offset), -0.5, 0.5)
    width = config.width_unit_px * np.exp(np.clip(take(width_offset), -1.0, 1.0))
    return theta, depth, width, take(theta_cls)


def blurred_heat(heatmap_logits: np.ndarray, kernel: int) -> np.ndarray:
    """(H, W) float32 sigmoid of the logits, Gaussian-blurred with a ``kernel``-px kernel."""
    heat = 1.0 / (1.0 + np.exp(-np.asarray(heatmap_logits, dtype=np.float32)))
    return cv2.GaussianBlur(heat, (kernel, kernel), 0) if kernel > 1 else heat


def _theta_close(a: np.ndarray, b: float, limit: float) -> np.ndarray:
    d = np.abs(np.mod(a - b + np.pi / 2.0, np.pi) - np.pi / 2.0)  # theta is pi-periodic
    return d < limit


def select_centres(
    heat: np.ndarray,
    grid: tuple[np.ndarray, np.ndarray, np.ndarray],
    depth_m: np.ndarray,
    k: int,
    model: ModelConfig,
    config: InferenceConfig,
    rng: np.random.Generator | None = None,
) -> Centres:
    """Up to ``k`` centres, best first (see the module docstring).

    Args:
        heat: (H, W) blurred heat (:func:`blurred_heat`).
        grid: (theta, depth_shift_m, width_px), each (rows, cols), from :func:`decode_grid`.
        depth_m: (H, W) observed depth; pixels without depth are never centres.
        k: the number of cells to take.
        rng: needed with ``config.heatmap_centres = False`` (random valid pixels instead).
    """
    cell = model.cell_px
    rows, cols = model.grid_shape
    theta_g, depth_g, width_g = grid
    h = np.where(depth_m[: rows * cell, : cols * cell] > 0, heat[: rows * cell, : cols * cell], -1.0)
    if not config.heatmap_centres:
        if rng is None:
            raise ValueError("random centres (heatmap_centres = false) need an rng")
        valid = np.flatnonzero(h.ravel() >= 0)
        pick = rng.choice(valid, size=min(k, len(valid)), replace=False) if len(valid) else valid
        v, u = np.divmod(pick, cols * cell)
        r, c = v // cell, u // cell
        return Centres(
            u.astype(float), v.astype(float), theta_g[r, c], depth_g[r, c], width_g[r, c], heat[v, u]
        )
    blocks = h.reshape(rows, cell, cols, cell).transpose(0, 2, 1, 3).reshape(rows, cols, cell * cell)
    arg = blocks.argmax(axis=2)
    best = np.take_along_axis(blocks, arg[..., None], axis=2)[..., 0]
    order = np.argsort(-best.ravel(), kind="stable")
    order = order[best.ravel()[order] > config.heat_threshold]
    r, c = np.divmod(order, cols)
    dv, du = np.divmod(arg[r, c], cell)
    u, v = (c * cell + du).astype(float), (r * cell + dv).astype(float)
    theta = theta_g[r, c]
    keep: list[int] = []
    limit = np.radians(config.reject_theta_deg)
    for i in range(len(order)):
        if len(keep) == k:
            break
        if keep:
            j = np.asarray(keep)
            near = np.hypot(u[j] - u[i], v[j] - v[i]) < config.reject_px
            if np.any(near & _theta_close(theta[j], theta[i], limit)):
                continue
        keep.append(i)
    j = np.asarray(keep, dtype=int)
    return Centres(u[j], v[j], theta[j], depth_g[r[j], c[j]], width_g[r[j], c[j]], best.ravel()[order[j]])


def ghm_centres(
    heat_logits: np.ndarray,
    heads: list[np.ndarray],
    depth_m: np.ndarray,
    k: int,
    model: ModelConfig,
    config: InferenceConfig,
    rng: np.random.Generator | None = None,
) -> Centres:
    """Step 1 on one image's GHM outputs (:func:`hggd_sim.detectors.hggd.model.ghm_numpy`):
    the grid decoded, the heat blurred, up to ``k`` centres selected."""
    grid = decode_grid(*heads, model)[:3]
    return select_centres(blurred_heat(heat_logits, config.blur_kernel), grid, depth_m, k, model, config, rng)


def lift_centres(
    centres: Centres, depth_m: np.ndarray, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Back-project centres: (M, 3) camera-frame points, (M, 3, 3) base frames R0, (M,) width_m.

    Centres on pixels without depth get z = the shift alone; callers drop them first.
    """
    n = len(centres)
    surface = depth_m[centres.v.astype(int), centres.u.astype(int)].astype(np.float64)
    tuples = GraspTuples(
        centres.u,
        centres.v,
        centres.theta,
        np.zeros(n),
        centres.width_px,
        centres.depth_shift_m,
        np.zeros(n),
        np.zeros(n),
    )
    T, width = decode(tuples, K, np.eye(4), surface)
    return T[:, :3, 3], T[:, :3, :3], width


@dataclass(frozen=True)
class SceneCloud:
    """The scene cloud of one view and the 3-D grid of its feature cells.

    Attributes:
        points: (N, 3) float32 camera-frame points (valid pixels, subsampled).
        tree: KD-tree over ``points``.
        grid_points: (G, 3) camera-frame positions of the grid cells with depth.
        grid_index: (G,) flat cell index (row * cols + col) of each.
        grid_tree: KD-tree over ``grid_points``.
    """

    points: np.ndarray
    tree: cKDTree
    grid_points: np.ndarray
    grid_index: np.ndarray
    grid_tree: cKDTree


def scene_cloud(
    depth_m: np.ndarray, K: np.ndarray, model: ModelConfig, rng: np.random.Generator
) -> SceneCloud:
    """Back-project ``scene_points`` valid pixels drawn at random (all if fewer); lift the grid cells.

    The pixels are drawn before back-projecting, which gives the same cloud as subsampling
    the full back-projection and costs a tenth of it.
    """
    depth = np.asarray(depth_m, dtype=np.float32)
    valid_px = np.flatnonzero(depth.ravel() > 0)
    if len(valid_px) > model.scene_points:
        valid_px = valid_px[rng.choice(len(valid_px), model.scene_points, replace=False)]
    v, u = np.divmod(valid_px, depth.shape[1])
    z = depth.ravel()[valid_px]
    Kf = np.asarray(K, dtype=np.float64)
    points = np.stack([(u - Kf[0, 2]) / Kf[0, 0] * z, (v - Kf[1, 2]) / Kf[1, 1] * z, z], axis=1).astype(
        np.float32
    )
    cell = model.cell_px
    rows, cols = model.grid_shape
    centre_px = np.arange(cell // 2, rows * cell, cell), np.arange(cell // 2, cols * cell, cell)
    sub = np.asarray(depth_m, dtype=np.float64)[np.ix_(*centre_px)]
    vv, uu = np.meshgrid(centre_px[0].astype(float), centre_px[1].astype(float), indexing="ij")
    valid = sub > 0
    z = sub[valid]
    K = np.asarray(K, dtype=np.float64)
    x = (uu[valid] - K[0, 2]) / K[0, 0] * z
    y = (vv[valid] - K[1, 2]) / K[1, 1] * z
    grid_points = np.stack([x, y, z], axis=1).astype(np.float32)
    grid_index = np.flatnonzero(valid.ravel())
    # Unbalanced, uncompacted trees build about twice as fast and query as fast here.
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    return SceneCloud(points, tree, grid_points, grid_index, cKDTree(grid_points))


@dataclass(frozen=True)
class Regions:
    """R local regions ready for NMG.

    Regions overlap, so the fusion cells are stored once per distinct cloud point.

    Attributes:
        keep: (M,) bool, which of the input centres became regions (R = keep.sum()).
        points: (R, N_g, 3) float32 points in each centre's R0 frame, metres.
        fusion_cells: (P, k) int64 flat grid-cell indices (row * cols + col) of the P
            distinct cloud points the regions hold, for semantic fusion.
        fusion_point: (R, N_g) int64, the row of ``fusion_cells`` of each region point.
    """

    keep: np.ndarray
    points: np.ndarray
    fusion_cells: np.ndarray
    fusion_point: np.ndarray

    @staticmethod
    def empty(n_centres: int, model: ModelConfig) -> Regions:
        return Regions(
            np.zeros(n_centres, dtype=bool),
            np.zeros((0, model.group_points, 3), np.float32),
            np.zeros((0, model.fusion_neighbours), np.int64),
            np.zeros((0, model.group_points), np.int64),
        )


def gather_regions(
    cloud: SceneCloud,
    centre_m: np.ndarray,
    R0: np.ndarray,
    width_m: np.ndarray,
    model: ModelConfig,
    rng: np.random.Generator,
) -> Regions:
    """Ball query, farthest-point sampling and fusion neighbours (module docstring, step 3)."""
    n_g, k = model.group_points, model.fusion_neighbours
    keep = np.zeros(len(centre_m), dtype=bool)
    groups = []
    if len(cloud.points) == 0 or len(cloud.grid_points) < k:
        return Regions.empty(len(centre_m), model)
    neighbours = cloud.tree.query_ball_point(centre_m, r=width_m, workers=1)
    for i, idx in enumerate(neighbours):
        if len(idx) <= model.min_region_points:
            continue
        idx = np.asarray(idx)
        if len(idx) > n_g:
            start = int(rng.integers(len(idx)))  # fpsample's own start would be unseeded
            idx = idx[fpsample.bucket_fps_kdline_sampling(cloud.points[idx], n_g, h=3, start_idx=start)]
        elif len(idx) < n_g:
            idx = np.concatenate([idx, idx[rng.choice(len(idx), n_g - len(idx))]])
        keep[i] = True
        groups.append(idx)
    if not groups:
        return Regions.empty(len(centre_m), model)
    index = np.stack(groups)  # (R, N_g) into the cloud
    pts = cloud.points[index]  # (R, N_g, 3) camera frame
    distinct, inverse = np.unique(index, return_inverse=True)
    _, nearest = cloud.grid_tree.query(cloud.points[distinct], k=k, workers=-1)
    local = np.einsum("rji,rnj->rni", R0[keep], pts - centre_m[keep][:, None, :])  # R0^T (p - c)
    return Regions(
        keep,
        local.astype(np.float32),
        cloud.grid_index[nearest].astype(np.int64),
        inverse.reshape(index.shape).astype(np.int64),
    )
