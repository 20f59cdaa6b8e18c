"""HGGD network pieces: head shapes and ranges, region aggregation, anchors, targets, losses, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from scipy.spatial.transform import Rotation  # noqa: E402

from hggd_sim.detectors.hggd import losses  # noqa: E402
from hggd_sim.detectors.hggd.ghm import GHM, preprocess  # noqa: E402
from hggd_sim.detectors.hggd.model import (  # noqa: E402
    HGGD,
    decode_local,
    load_checkpoint,
    save_checkpoint,
)
from hggd_sim.detectors.hggd.model_config import InferenceConfig, ModelConfig, initial_anchors  # noqa: E402
from hggd_sim.detectors.hggd.nmg import NMG, Anchors, FusedNMG, fitting_error, shift_step  # noqa: E402
from hggd_sim.detectors.hggd.regions import (  # noqa: E402
    Centres,
    decode_grid,
    gather_regions,
    lift_centres,
    scene_cloud,
    select_centres,
)
from hggd_sim.detectors.hggd.targets import (  # noqa: E402
    anchor_rotations,
    grid_targets,
    heatmap_target,
    region_targets,
)
from hggd_sim.errors import HggdSimError  # noqa: E402

MC = ModelConfig()
W_LO, W_HI = 50.0 / np.e, 50.0 * np.e
RX_PI = np.diag([1.0, -1.0, -1.0])


def _small_input(seed: int, batch: int = 2) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(batch, 4, 64, 96, generator=g) * 2.0 - 1.0


# ------------------------------------------------------------------ network


def test_ghm_heads_shapes_ranges_and_parameter_count():
    torch.manual_seed(0)
    ghm = GHM(MC).eval()
    n_params = sum(p.numel() for p in ghm.parameters())
    assert abs(n_params - 1.6e6) / 1.6e6 < 0.15
    x = torch.rand(1, 4, 360, 640) * 2.0 - 1.0
    out = ghm(x)  # gradients on: the features must come back detached
    assert out["heatmap"].shape == (1, 1, 360, 640)
    for k in ("theta_cls", "theta_offset", "depth_offset", "width_offset"):
        assert out[k].shape == (1, 6, 45, 80), k
        assert out[k].requires_grad, k
    assert out["features"].shape == (1, 32, 45, 80)
    assert not out["features"].requires_grad
    assert all(torch.isfinite(v).all() for v in out.values())
    # Heat starts near 0.01 everywhere (the bias), not at 0.5.
    assert 0.001 < float(torch.sigmoid(out["heatmap"].detach()).mean()) < 0.05
    names = ("theta_cls", "theta_offset", "depth_offset", "width_offset")
    heads = [out[k][0].detach().numpy() for k in names]
    theta, depth, width, logit = decode_grid(*heads, MC)
    assert theta.shape == depth.shape == width.shape == logit.shape == (45, 80)
    np.testing.assert_allclose(logit, heads[0].max(axis=0))
    assert np.all(np.abs(theta) <= np.pi / 2 + 1e-9)
    assert np.all(np.abs(depth) <= 0.02 + 1e-9)
    assert np.all((width >= W_LO - 1e-6) & (width <= W_HI + 1e-6))


def test_decode_grid_clips_every_offset():
    """Raw head outputs far outside the trained ranges still decode inside the clip ranges."""
    rng = np.random.default_rng(0)
    heads = [rng.normal(0.0, 3.0, (6, 45, 80)) for _ in range(4)]
    theta, depth, width, _ = decode_grid(*heads, MC)
    assert np.all(np.abs(theta) <= np.pi / 2 + 1e-9)
    assert np.abs(depth).max() == pytest.approx(0.02)
    assert width.min() == pytest.approx(W_LO) and width.max() == pytest.approx(W_HI)
    # Each cell uses the best class: the decoded theta lies within (or on the edge of) its bin.
    best = np.argmax(heads[0], axis=0)
    lo = -np.pi / 2 + best * np.pi / 6
    assert np.all((theta >= lo - 1e-9) & (theta <= lo + np.pi / 6 + 1e-9))


def test_nmg_shapes_and_parameter_count():
    torch.manual_seed(0)
    nmg = NMG(MC).eval()
    n_params = sum(p.numel() for p in nmg.parameters())
    assert abs(n_params - 1.8e6) / 1.8e6 < 0.15
    r = 5
    with torch.no_grad():
        logits, offsets = nmg(torch.randn(r, 512, 3) * 0.02, torch.randn(r, 512, 32), torch.randn(r, 3))
    assert logits.shape == (r, 49) and offsets.shape == (r, 49, 3)
    assert torch.isfinite(logits).all() and torch.isfinite(offsets).all()
    # Without fusion the point MLP takes 64 channels and no semantic input.
    plain = NMG(ModelConfig(fusion=False)).eval()
    with torch.no_grad():
        logits, _ = plain(torch.randn(r, 512, 3) * 0.02, None, torch.randn(r, 3))
    assert logits.shape == (r, 49)


def test_fused_nmg_matches_nmg_in_eval_mode():
    torch.manual_seed(0)
    for config in (MC, ModelConfig(fusion=False)):
        nmg = NMG(config)
        nmg.train()
        with torch.no_grad():  # BatchNorm statistics away from (0, 1) so that folding matters
            nmg(torch.randn(6, 512, 3) * 0.05 + 0.01, torch.randn(6, 512, 32) + 0.5, torch.randn(6, 3))
        nmg.eval()
        fused = FusedNMG(nmg)
        pts, sem, g2 = torch.randn(4, 512, 3) * 0.02, torch.randn(4, 512, 32), torch.randn(4, 3)
        sem = sem if config.fusion else None
        with torch.no_grad():
            want, got = nmg(pts, sem, g2), fused(pts, sem, g2)
        for w, g in zip(want, got):
            assert g.shape == w.shape
            torch.testing.assert_close(g, w, rtol=1e-4, atol=1e-4)


def test_fusion_max_pools_the_nearest_grid_features():
    """HGGD.local hands NMG, per point, the max over its fusion cells of that region's image
    (cells numbered across the batch, one row of cells per distinct point)."""
    model = HGGD(MC)
    seen = {}

    class Capture(torch.nn.Module):
        def forward(self, points, semantic, grasp2d):
            seen["semantic"] = semantic
            return torch.zeros(len(points), 49), torch.zeros(len(points), 49, 3)

    model.nmg = Capture()
    g = torch.Generator().manual_seed(0)
    features = torch.randn(2, 32, 45, 80, generator=g)
    image = torch.tensor([1, 0, 1])
    fusion = torch.randint(0, 45 * 80, (3, 16, 8), generator=g)
    # Regions 0 and 2 (image 1) share their first 5 points: those are one distinct point each.
    fusion[2, :5] = fusion[0, :5]
    point = torch.arange(48).view(3, 16)
    point[2, :5] = point[0, :5]
    cells = torch.zeros(48, 8, dtype=torch.long)
    cells[point.reshape(-1)] = (fusion + image[:, None, None] * 45 * 80).reshape(-1, 8)
    model.local(features, torch.zeros(3, 16, 3), cells, point, torch.zeros(3, 3))
    flat = features.flatten(2).numpy()
    expected = np.stack([flat[b][:, fusion[i].numpy()].max(axis=2).T for i, b in enumerate(image.tolist())])
    assert seen["semantic"].shape == (3, 16, 32)
    np.testing.assert_allclose(seen["semantic"].numpy(), expected)


def test_preprocess_centres_depth_and_scales_rgb():
    depth = np.full((4, 6), 0.5, np.float32)
    depth[0, 0] = 0.0  # invalid: not in the mean, left at 0 - mean
    depth[1, 1] = 3.0  # far: clipped to +1
    rgb = np.zeros((4, 6, 3), np.uint8)
    rgb[..., 1] = 255
    x = preprocess(rgb, depth)
    mean = (0.5 * 22 + 3.0) / 23
    assert x.shape == (4, 4, 6) and x.dtype == np.float32
    assert x[0, 2, 2] == pytest.approx(0.5 - mean)
    assert x[0, 1, 1] == pytest.approx(1.0) and x[0, 0, 0] == pytest.approx(-mean)
    np.testing.assert_array_equal(x[1:].reshape(3, -1).mean(axis=1), [0.0, 1.0, 0.0])


# ------------------------------------------------------------------ regions


def test_select_centres_order_rejection_and_validity():
    heat = np.zeros((360, 640), np.float32)
    depth = np.full((360, 640), 0.6, np.float32)
    theta = np.zeros((45, 80))
    shift = np.full((45, 80), 0.005)
    width = np.full((45, 80), 60.0)
    peaks = {  # name: (u, v, heat)
        "A": (100, 50, 0.9),
        "F": (103, 46, 0.85),  # 5 px from A but theta differs by 1 rad: kept
        "B": (105, 50, 0.8),  # 5 px from A, theta within 30 degrees: rejected
        "C": (300, 200, 0.7),
        "D": (500, 300, 0.95),  # no depth there: never a centre
    }
    for u, v, h in peaks.values():
        heat[v, u] = h
    depth[300, 500] = 0.0
    theta[46 // 8, 103 // 8] = 1.0
    theta[50 // 8, 105 // 8] = 0.1
    width[200 // 8, 300 // 8] = 80.0
    c = select_centres(heat, (theta, shift, width), depth, 10, MC, InferenceConfig())
    np.testing.assert_array_equal(np.stack([c.u, c.v], axis=1), [[100, 50], [103, 46], [300, 200]])
    np.testing.assert_allclose(c.heat, [0.9, 0.85, 0.7])
    np.testing.assert_allclose(c.theta, [0.0, 1.0, 0.0])
    np.testing.assert_allclose(c.width_px, [60.0, 60.0, 80.0])
    assert len(select_centres(heat, (theta, shift, width), depth, 2, MC, InferenceConfig())) == 2
    # A higher threshold drops the weaker centres.
    strict = select_centres(heat, (theta, shift, width), depth, 10, MC, InferenceConfig(heat_threshold=0.8))
    np.testing.assert_array_equal(strict.u, [100, 103])


def _plane(z: float = 0.5):
    K = np.array([[450.0, 0.0, 320.0], [0.0, 450.0, 180.0], [0.0, 0.0, 1.0]])
    return np.full((360, 640), z, np.float32), K


def test_lift_and_gather_regions_on_a_plane():
    depth, K = _plane(0.5)
    rng = np.random.default_rng(0)
    cloud = scene_cloud(depth, K, MC, rng)
    assert cloud.points.shape == (MC.scene_points, 3)
    assert len(cloud.grid_points) == 45 * 80
    centres = Centres(
        np.array([320.0, 100.0]),
        np.array([180.0, 60.0]),
        np.array([0.3, -1.0]),
        np.array([0.01, 0.0]),
        np.array([90.0, 60.0]),
        np.array([0.9, 0.8]),
    )
    c, R0, width = lift_centres(centres, depth, K)
    np.testing.assert_allclose(c[0], [0.0, 0.0, 0.51])
    np.testing.assert_allclose(width, centres.width_px * c[:, 2] / 450.0)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R0, R0), [np.eye(3)] * 2, atol=1e-12)
    np.testing.assert_allclose(R0[:, :, 0], c / np.linalg.norm(c, axis=1, keepdims=True))  # approach = ray
    # The second centre lies off the plane by more than its width: no region.
    c[1, 2] += 0.2
    regions = gather_regions(cloud, c, R0, width, MC, rng)
    np.testing.assert_array_equal(regions.keep, [True, False])
    assert regions.points.shape == (1, MC.group_points, 3)
    assert regions.fusion_point.shape == (1, MC.group_points)
    assert regions.fusion_cells.shape == (MC.group_points, MC.fusion_neighbours)  # no repeats
    fusion_index = regions.fusion_cells[regions.fusion_point]  # (1, N_g, k)
    local = regions.points[0].astype(np.float64)
    assert np.linalg.norm(local, axis=1).max() <= width[0] + 1e-6
    # The plane lies 1 cm in front of the centre along the approach (the ray at the image centre).
    np.testing.assert_allclose(local[:, 0], -0.01, atol=1e-5)
    assert len(np.unique(local, axis=0)) == MC.group_points  # enough points: no repeats
    # Reproducible: the same generator gives the same regions (farthest-point start included).
    again = [gather_regions(cloud, c, R0, width, MC, np.random.default_rng(5)) for _ in range(2)]
    np.testing.assert_array_equal(again[0].points, again[1].points)
    # Fusion cells are the nearest grid cells in 3-D (compared by distance: the grid has ties).
    world = local @ R0[0].T + c[0]
    d_all = np.linalg.norm(world[:50, None, :] - cloud.grid_points[None], axis=2)
    assert np.array_equal(cloud.grid_index, np.arange(45 * 80))  # every cell has depth
    got = np.sort(np.take_along_axis(d_all, fusion_index[0, :50], axis=1), axis=1)
    np.testing.assert_allclose(got, np.sort(d_all, axis=1)[:, : MC.fusion_neighbours], atol=1e-6)


def test_overlapping_regions_store_each_point_s_fusion_cells_once():
    depth, K = _plane(0.5)
    cloud = scene_cloud(depth, K, MC, np.random.default_rng(0))
    centres = Centres(
        np.array([320.0, 330.0]),
        np.array([180.0, 182.0]),
        np.array([0.3, 0.3]),
        np.zeros(2),
        np.array([90.0, 90.0]),
        np.array([0.9, 0.8]),
    )
    c, R0, width = lift_centres(centres, depth, K)
    regions = gather_regions(cloud, c, R0, width, MC, np.random.default_rng(1))
    assert regions.keep.all()
    world = np.einsum("rij,rnj->rni", R0, regions.points.astype(np.float64)) + c[:, None]
    # Two region points share a row exactly when they are the same cloud point.
    _, point = np.unique(world.reshape(-1, 3).round(6), axis=0, return_inverse=True)
    assert len(regions.fusion_cells) == point.max() + 1 < 2 * MC.group_points
    row = regions.fusion_point.reshape(-1)
    np.testing.assert_array_equal(row[:, None] == row[None, :], point[:, None] == point[None, :])
    # And each row holds that point's nearest grid cells.
    d_all = np.linalg.norm(world[1, :40, None, :] - cloud.grid_points[None], axis=2)
    got = np.take_along_axis(d_all, regions.fusion_cells[regions.fusion_point[1, :40]], axis=1)
    nearest = np.sort(d_all, axis=1)[:, : MC.fusion_neighbours]
    np.testing.assert_allclose(np.sort(got, axis=1), nearest, atol=1e-6)


def test_decode_local_geometry():
    model = HGGD(MC)
    gamma, beta = model.nmg.anchors.angles()
    R0 = Rotation.from_rotvec([0.2, -0.4, 0.9]).as_matrix()[None]
    centre = np.array([[0.05, -0.02, 0.6]])
    prob = np.full((1, 49), 0.01)
    wide = 0  # gamma index 0 (about -77 degrees): dropped
    a1, a2 = 3 * 7 + 2, 4 * 7 + 6
    prob[0, [wide, a1, a2]] = [0.9, 0.8, 0.7]
    offsets = np.zeros((1, 49, 3))
    offsets[0, a1] = [0.5, 0.0, -0.25]
    offsets[0, a2] = [3.0, -2.0, 0.0]  # clipped to +-1
    config = InferenceConfig(top_anchors=3)
    cloud = np.zeros((5, 3), np.float32)
    out = decode_local(centre, R0, np.array([0.04]), np.array([0.9]), prob, offsets, model, config, cloud)
    np.testing.assert_allclose(out.score, [0.8, 0.7])
    assert out.cloud_camera is cloud
    np.testing.assert_allclose(out.width_m, [0.04, 0.04])
    for T, a, off in zip(out.T_camera_grasp, (a1, a2), ([0.5, 0.0, -0.25], [1.0, -1.0, 0.0])):
        np.testing.assert_allclose(T[:3, :3], R0[0] @ anchor_rotations(gamma[[a]], beta[[a]])[0], atol=1e-12)
        np.testing.assert_allclose(T[:3, 3], centre[0] + R0[0] @ (0.02 * np.array(off)), atol=1e-12)
        np.testing.assert_allclose(T[3], [0, 0, 0, 1])
    config = InferenceConfig(top_anchors=3, centre_refine=False)
    plain = decode_local(centre, R0, np.array([0.04]), np.array([0.9]), prob, offsets, model, config, cloud)
    np.testing.assert_allclose(plain.T_camera_grasp[:, :3, 3], np.repeat(centre, 2, axis=0))


# ------------------------------------------------------------------ anchors


def test_anchor_shifting_fits_a_skewed_distribution():
    rng = np.random.default_rng(0)
    angles = np.clip(rng.normal(0.1, 0.12, 5000), -1.5, 1.5)
    anchors = initial_anchors(7)
    before = fitting_error(anchors, angles)
    for _ in range(10):
        anchors = shift_step(anchors, angles)
    after = fitting_error(anchors, angles)
    assert after < 0.6 * before
    assert np.all(np.diff(anchors) > 0)  # still sorted
    # The anchors moved towards the data: more of them now lie within 2 std of its mean.
    assert np.sum(np.abs(anchors - 0.1) < 0.24) > np.sum(np.abs(initial_anchors(7) - 0.1) < 0.24)


def test_anchor_shifting_keeps_uniform_anchors():
    rng = np.random.default_rng(1)
    angles = rng.uniform(-np.pi / 2, np.pi / 2, 20000)
    start = initial_anchors(7)
    np.testing.assert_allclose(start / (np.pi / 2), np.arange(-6, 7, 2) / 7, atol=1e-12)
    anchors = start
    for _ in range(5):
        anchors = shift_step(anchors, angles)
    assert np.abs(np.degrees(anchors - start)).max() < 2.0
    assert fitting_error(anchors, angles) <= fitting_error(start, angles) + 1e-3
    # For uniform data the error of the midpoints is a quarter of the bin width.
    assert fitting_error(start, angles) == pytest.approx(np.pi / 7 / 4, rel=0.02)


def test_anchors_observe_waits_for_the_buffer():
    anchors = Anchors(7, buffer_size=100)
    rng = np.random.default_rng(2)
    first = np.stack([rng.normal(0.3, 0.05, 60), rng.normal(-0.4, 0.05, 60)], axis=1)
    second = np.stack([rng.normal(0.3, 0.05, 40), rng.normal(-0.4, 0.05, 40)], axis=1)
    assert not anchors.observe(first)
    assert not anchors.observe(second)  # exactly 100: not more than the buffer
    np.testing.assert_array_equal(anchors.gamma.numpy(), initial_anchors(7).astype(np.float32))
    third = np.array([[0.3, -0.4]])
    assert anchors.observe(third)
    data = np.concatenate([first, second, third])
    np.testing.assert_allclose(anchors.gamma.numpy(), shift_step(initial_anchors(7), data[:, 0]), atol=1e-6)
    np.testing.assert_allclose(anchors.beta.numpy(), shift_step(initial_anchors(7), data[:, 1]), atol=1e-6)
    assert not np.allclose(anchors.gamma.numpy(), anchors.beta.numpy())
    # The buffer was cleared: 100 more are needed before the next shift.
    assert not anchors.observe(first)
    g, b = anchors.angles()
    assert g.shape == b.shape == (49,)
    assert g[3 * 7 + 5] == pytest.approx(float(anchors.gamma[3]))
    assert b[3 * 7 + 5] == pytest.approx(float(anchors.beta[5]))


# ------------------------------------------------------------------ losses


def test_heatmap_loss_zero_at_target_positive_away():
    target = torch.from_numpy(heatmap_target(np.array([100.0, 300.0]), np.array([50.0, 200.0]), (360, 640)))
    exact = torch.where(target >= 0.99, 20.0, -20.0)
    assert float(losses.heatmap_loss(exact, target)) < 1e-6
    assert float(losses.heatmap_loss(torch.zeros_like(target), target)) > 0.1
    assert float(losses.heatmap_loss(-exact, target)) > 10.0
    # Negatives near a centre are forgiven by (1 - t)^4: a false positive next to a centre
    # costs less than one far away.
    near, far = exact.clone(), exact.clone()
    near[50, 102] = 3.0
    far[50, 400] = 3.0
    assert 0 < float(losses.heatmap_loss(near, target)) < float(losses.heatmap_loss(far, target))


def test_focal_loss_zero_at_soft_targets_and_retinanet_for_hard():
    rng = np.random.default_rng(0)
    t = rng.uniform(0.05, 0.95, (4, 49))
    t[:, :5], t[:, 5:10] = 0.0, 1.0
    t = torch.from_numpy(t)
    logit = torch.log(t / (1 - t)).clamp(-20.0, 20.0)
    assert float(losses.focal_loss(logit, t)) < 1e-5
    assert float(losses.focal_loss(logit, t, per_positive=True)) < 1e-5
    assert float(losses.focal_loss(torch.zeros_like(t), t)) > 0.1
    assert float(losses.focal_loss(-logit, t)) > 1.0
    # Hard targets: RetinaNet's alpha_t (1 - p_t)^2 (-log p_t), summed over classes, mean over rows.
    z = torch.tensor([[0.3, -1.2, 2.0]], dtype=torch.float64)
    hard = torch.tensor([[1.0, 0.0, 1.0]], dtype=torch.float64)
    p = torch.sigmoid(z)
    p_t = torch.where(hard > 0, p, 1 - p)
    alpha_t = torch.where(hard > 0, 0.25, 0.75)
    expected = float((alpha_t * (1 - p_t) ** 2 * -torch.log(p_t)).sum())
    assert float(losses.focal_loss(z, hard)) == pytest.approx(expected, rel=1e-4)
    assert float(losses.focal_loss(z, hard, per_positive=True)) == pytest.approx(expected / 2, rel=1e-4)


def test_masked_smooth_l1():
    pred = torch.zeros(2, 49, 3, requires_grad=True)
    target = torch.zeros(2, 49, 3)
    mask = torch.zeros(2, 49, dtype=torch.bool)
    empty = losses.masked_smooth_l1(pred, target + 5.0, mask)
    assert float(empty.detach()) == 0.0
    empty.backward()  # still part of the graph
    mask[0, 3] = mask[1, 7] = True
    assert float(losses.masked_smooth_l1(pred, target, mask)) == pytest.approx(0.0)
    shifted = target.clone()
    shifted[0, 3] = torch.tensor([0.5, 0.0, 2.0])  # smooth-L1: 0.125 and 1.5
    shifted[1, 8] = 100.0  # not masked: ignored
    assert float(losses.masked_smooth_l1(pred, shifted, mask)) == pytest.approx((0.125 + 1.5) / 6)


# ------------------------------------------------------------------ targets


def test_grid_targets_decode_back_to_the_label():
    u = np.array([123.4, 400.0, 600.2])
    v = np.array([77.8, 200.0, 300.0])
    theta = np.array([0.7, -np.pi / 2 + 1e-4, np.pi / 2 - 1e-4])
    width = np.array([60.0, 25.0, 200.0])  # the last is beyond 50 e px
    depth = np.array([0.013, -0.015, 0.03])  # the last is beyond 20 mm
    g = grid_targets(u, v, theta, width, depth, MC)
    assert g.cls.shape == g.mask.shape == (6, 45, 80) and g.mask.sum() == 3
    theta_d, depth_d, width_d, _ = decode_grid(g.cls, g.theta_offset, g.depth, g.width, MC)
    r, c = np.rint(v).astype(int) // 8, np.rint(u).astype(int) // 8
    np.testing.assert_allclose(theta_d[r, c], theta, atol=1e-6)
    np.testing.assert_allclose(width_d[r, c], [60.0, 25.0, W_HI], rtol=1e-5)
    np.testing.assert_allclose(depth_d[r, c], [0.013, -0.015, 0.02], atol=1e-7)
    np.testing.assert_allclose(g.cls[g.mask], 2 / (1 + np.exp(-1.0)) - 1)
    # Labels sharing a (cell, bin) are averaged; the class target grows with their count.
    two = grid_targets(
        np.array([10.0, 12.0]),
        np.array([10.0, 9.0]),
        np.array([0.1, 0.2]),
        np.array([40.0, 60.0]),
        np.array([0.0, 0.02]),
        MC,
    )
    b = int((0.1 + np.pi / 2) // (np.pi / 6))
    assert two.mask.sum() == 1 and two.mask[b, 1, 1]
    assert two.width[b, 1, 1] == pytest.approx(np.mean(np.log([0.8, 1.2])), rel=1e-5)
    assert two.depth[b, 1, 1] == pytest.approx(0.25)
    assert two.cls[b, 1, 1] == pytest.approx(2 / (1 + np.exp(-2.0)) - 1)


def test_heatmap_target_blob():
    h = heatmap_target(np.array([200.2]), np.array([99.6]), (360, 640))
    assert h[100, 200] == pytest.approx(1.0) and h.max() == pytest.approx(1.0)
    patch = h[100 - 12 : 100 + 13, 200 - 12 : 200 + 13]
    np.testing.assert_allclose(patch, patch[::-1], atol=1e-7)
    np.testing.assert_allclose(patch, patch.T, atol=1e-7)
    assert h[100, 203] == pytest.approx(np.exp(-9 / (2 * 3.5**2)), rel=1e-5)
    assert h[100, 210] > 0 and h[100, 211] == 0 and h[108, 207] == 0  # radius 10 px
    assert np.count_nonzero(h) == np.count_nonzero(patch)
    # Edges are cropped, not wrapped; merged by max.
    e = heatmap_target(np.array([0.0, 3.0]), np.array([0.0, 0.0]), (360, 640))
    assert e[0, 0] == pytest.approx(1.0) and e[0, 3] == pytest.approx(1.0) and e[:, -5:].max() == 0


def _label(R: np.ndarray, c: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, c
    return T[None]


def test_region_targets_soft_labels_symmetry_and_offsets():
    gamma, beta = (np.repeat(initial_anchors(7), 7), np.tile(initial_anchors(7), 7))
    R0 = Rotation.from_rotvec([0.3, 0.5, -0.2]).as_matrix()
    centre = np.array([0.02, -0.03, 0.55])
    a = 2 * 7 + 4
    R_label = R0 @ anchor_rotations(gamma[[a]], beta[[a]])[0]
    tg = region_targets(centre[None], R0[None], _label(R_label, centre), gamma, beta, MC)
    assert tg.soft.shape == (1, 49) and tg.offset.shape == (1, 49, 3)
    assert tg.soft[0, a] == pytest.approx(1.0, abs=1e-6)
    others = np.delete(tg.soft[0], a)
    assert others.max() < 0.9 and 0 < others.max()  # the neighbouring anchors get partial credit
    np.testing.assert_allclose(tg.matched, [[gamma[a], beta[a]]], atol=1e-6)
    # The symmetric twin is the same grasp.
    twin = region_targets(centre[None], R0[None], _label(R_label @ RX_PI, centre), gamma, beta, MC)
    np.testing.assert_allclose(twin.soft, tg.soft, atol=1e-6)
    np.testing.assert_allclose(twin.matched, tg.matched, atol=1e-6)
    # 3 cm away: not this region's label.
    far = region_targets(centre[None], R0[None], _label(R_label, centre + [0.0, 0.03, 0.0]), gamma, beta, MC)
    assert far.soft.max() == 0 and not far.offset_mask.any() and len(far.matched) == 0
    # Displaced 1 cm along R0's x: offset 0.5 along x, supervised where the soft label is high.
    moved = region_targets(centre[None], R0[None], _label(R_label, centre + 0.01 * R0[:, 0]), gamma, beta, MC)
    np.testing.assert_allclose(moved.soft, tg.soft, atol=1e-6)
    np.testing.assert_allclose(moved.offset[0, a], [0.5, 0.0, 0.0], atol=1e-6)
    np.testing.assert_array_equal(moved.offset_mask[0], moved.soft[0] > 0.5)
    assert moved.offset_mask[0, a]


# ------------------------------------------------------------------ checkpoints


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    model = HGGD(MC)
    model.train()
    with torch.no_grad():  # move the BatchNorm statistics away from their defaults
        model.ghm(_small_input(0))
        model.nmg(torch.randn(4, 512, 3) * 0.02, torch.randn(4, 512, 32), torch.randn(4, 3))
    model.nmg.anchors.buffer_size = 10
    assert model.nmg.anchors.observe(np.random.default_rng(0).normal([0.2, -0.3], 0.05, (20, 2)))
    assert not np.allclose(model.nmg.anchors.gamma.numpy(), initial_anchors(7))
    model.eval()
    path = save_checkpoint(tmp_path / "ck" / "model.pt", model, {"step": 7})
    assert path.is_file() and not list(path.parent.glob("*.tmp*"))
    loaded, payload = load_checkpoint(path)
    assert payload["step"] == 7 and not loaded.training
    assert loaded.config == MC
    np.testing.assert_array_equal(loaded.nmg.anchors.gamma.numpy(), model.nmg.anchors.gamma.numpy())
    np.testing.assert_array_equal(loaded.nmg.anchors.beta.numpy(), model.nmg.anchors.beta.numpy())
    x = _small_input(1)
    pts, sem, g2 = torch.randn(3, 512, 3) * 0.02, torch.randn(3, 512, 32), torch.randn(3, 3)
    with torch.no_grad():
        a, b = model.ghm(x), loaded.ghm(x)
        for k in a:
            torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
        for u, w in zip(model.nmg(pts, sem, g2), loaded.nmg(pts, sem, g2)):
            torch.testing.assert_close(u, w, rtol=0, atol=0)
    # A model with another config is rebuilt from the checkpoint's config.
    small = HGGD(ModelConfig(k_r=5, fusion=False))
    other, _ = load_checkpoint(save_checkpoint(tmp_path / "small.pt", small))
    assert other.config.k_r == 5 and not other.config.fusion and len(other.nmg.anchors.gamma) == 5


def test_checkpoint_errors_name_the_file(tmp_path):
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"definitely not a torch file")
    with pytest.raises(HggdSimError, match="corrupt.pt"):
        load_checkpoint(corrupt)
    wrong = tmp_path / "wrong.pt"
    torch.save({"format": "something else", "state_dict": {}}, wrong)
    with pytest.raises(HggdSimError, match="wrong.pt.*format"):
        load_checkpoint(wrong)
    with pytest.raises(HggdSimError, match="missing.pt"):
        load_checkpoint(tmp_path / "missing.pt")
    # The right format with weights of another model.
    model = HGGD(MC)
    path = save_checkpoint(tmp_path / "bad-weights.pt", model)
    payload = torch.load(path, weights_only=True)
    payload["state_dict"] = {k: v for k, v in payload["state_dict"].items() if not k.startswith("nmg.")}
    torch.save(payload, path)
    with pytest.raises(HggdSimError, match="bad-weights.pt.*missing"):
        load_checkpoint(path)
