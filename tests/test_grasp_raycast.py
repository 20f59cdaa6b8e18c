"""Segment casting against meshes: analytic hits and a brute-force reference."""

from __future__ import annotations

import numpy as np
import trimesh

from hggd_sim.grasp.raycast import SegmentCaster


def _brute_first_t(mesh, origins, directions, max_t, min_t=0.0):
    """Reference: trimesh's plane-line intersection on every triangle, nearest per ray."""
    out = np.full(len(origins), np.inf)
    tri = mesh.triangles
    max_t = np.broadcast_to(max_t, (len(origins),))
    for i, (o, d) in enumerate(zip(origins, directions, strict=True)):
        n = mesh.face_normals
        denom = n @ d
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.einsum("ij,ij->i", n, tri[:, 0] - o) / denom
        p = o + t[:, None] * d
        bary = trimesh.triangles.points_to_barycentric(tri, p)
        inside = np.all(bary >= -1e-9, axis=1) & (np.abs(denom) > 1e-12)
        ok = inside & (t >= min_t) & (t <= max_t[i])
        if ok.any():
            out[i] = t[ok].min()
    return out


def test_box_hits_are_analytic():
    box = trimesh.creation.box([0.04, 0.06, 0.08])
    caster = SegmentCaster(box)
    origins = np.array([[-0.1, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.0]])
    dirs = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0]])
    hits = caster.first_hits(origins, dirs, max_t=np.array([1.0, 1.0, 0.1, 0.03]))
    np.testing.assert_array_equal(hits.hit, [True, True, False, False])
    np.testing.assert_allclose(hits.t[:2], [0.08, 0.03])
    np.testing.assert_allclose(hits.point[0], [-0.02, 0, 0])
    np.testing.assert_allclose(hits.normal[0], [-1, 0, 0])
    np.testing.assert_allclose(hits.normal[1], [0, 1, 0])  # leaving through +y from inside
    assert np.isinf(hits.t[2]) and hits.face[2] == -1 and np.isnan(hits.point[2]).all()
    # min_t skips the face a ray starts on.
    skip = caster.first_hits([[-0.02, 0.0, 0.0]], [[1.0, 0, 0]], 1.0, min_t=1e-6)
    np.testing.assert_allclose(skip.t, [0.04])


def test_random_segments_match_brute_force_on_a_fine_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)  # 5120 faces
    caster = SegmentCaster(sphere)
    rng = np.random.default_rng(2)
    origins = rng.uniform(-0.08, 0.08, (300, 3))
    dirs = rng.normal(scale=0.04, size=(300, 3)) - origins  # roughly towards the sphere
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    max_t = rng.uniform(0.0, 0.1, 300)
    hits = caster.first_hits(origins, dirs, max_t)
    reference = _brute_first_t(sphere, origins, dirs, max_t)
    np.testing.assert_array_equal(hits.hit, np.isfinite(reference))
    np.testing.assert_allclose(hits.t[hits.hit], reference[hits.hit], atol=1e-12)
    assert 0.2 < hits.hit.mean() < 0.9
    # Hits lie on the sphere; normals point outwards.
    np.testing.assert_allclose(np.linalg.norm(hits.point[hits.hit], axis=1), 0.05, atol=2e-4)
    radial = hits.point[hits.hit] / np.linalg.norm(hits.point[hits.hit], axis=1, keepdims=True)
    assert np.all(np.einsum("ij,ij->i", radial, hits.normal[hits.hit]) > 0.99)
