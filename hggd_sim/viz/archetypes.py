"""Rerun archetypes built from the project's types (meshes, poses, observations, grasps).

Every number handed to rerun as a scalar is a plain Python float (rerun 0.41 rejects, for
instance, a numpy float64 focal length); arrays are float32 or uint8.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import rerun as rr

from hggd_sim.grasp.grasps import Grasps
from hggd_sim.render.observation import Observation
from hggd_sim.viz.wireframe import grasp_wireframes, score_colors

#: Colour and line radius of the executed grasp.
CHOSEN_RGB = (255, 40, 200)
CHOSEN_RADIUS_SCALE = 2.0


class BodyMesh(NamedTuple):
    """The visual mesh of one body.

    Attributes:
        vertices: (V, 3) metres, in the body frame.
        faces: (F, 3) vertex indices.
        rgb: one colour (3 or 4 values) or one per vertex (V, 3 or 4); floats are read
            in [0, 1], ints in [0, 255].
    """

    vertices: np.ndarray
    faces: np.ndarray
    rgb: Sequence[float] | np.ndarray


def rgba_u8(colors: Sequence[float] | np.ndarray) -> np.ndarray:
    """Colours (..., 3 or 4) as uint8 RGBA (..., 4); floats are read in [0, 1], ints in [0, 255]."""
    c = np.asarray(colors)
    if c.ndim == 0 or c.shape[-1] not in (3, 4):
        raise ValueError(f"a colour needs 3 or 4 values, got shape {c.shape}")
    if c.dtype.kind == "f":
        c = np.round(np.clip(c, 0.0, 1.0) * 255.0)
    c = np.clip(c, 0, 255).astype(np.uint8)
    if c.shape[-1] == 3:
        c = np.concatenate([c, np.full(c.shape[:-1] + (1,), 255, dtype=np.uint8)], axis=-1)
    return c


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) float32 unit normals: the area-weighted mean of the adjacent face normals."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], face_n)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(length > 0, n / np.maximum(length, 1e-300), 0.0).astype(np.float32)


def mesh3d(mesh: BodyMesh | tuple) -> rr.Mesh3D:
    """A body's mesh in its own frame."""
    m = BodyMesh(*mesh)
    faces = np.asarray(m.faces)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"faces must be (F, 3), got {faces.shape}")
    rgba = rgba_u8(m.rgb)
    per_vertex = rgba.ndim == 2
    if per_vertex and len(rgba) != len(m.vertices):
        raise ValueError(f"{len(rgba)} vertex colours for {len(m.vertices)} vertices")
    return rr.Mesh3D(
        vertex_positions=np.asarray(m.vertices, dtype=np.float32),
        triangle_indices=faces.astype(np.uint32),
        vertex_normals=vertex_normals(m.vertices, faces),
        vertex_colors=rgba if per_vertex else None,
        albedo_factor=None if per_vertex else [int(v) for v in rgba],
    )


def transform3d(T_parent_child: np.ndarray) -> rr.Transform3D:
    """A rigid transform (4, 4) as rerun's child-to-parent Transform3D."""
    T = np.asarray(T_parent_child, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"a transform must be (4, 4), got {T.shape}")
    return rr.Transform3D(translation=T[:3, 3].tolist(), mat3x3=T[:3, :3].tolist())


def pinhole(obs: Observation, image_plane_distance_m: float = 0.1) -> rr.Pinhole:
    """The observation's intrinsics, OpenCV axes (x right, y down, z forward)."""
    return rr.Pinhole(
        image_from_camera=[[float(v) for v in row] for row in np.asarray(obs.K)],
        resolution=[float(obs.width), float(obs.height)],
        camera_xyz=rr.ViewCoordinates.RDF,
        image_plane_distance=float(image_plane_distance_m),
    )


def rgb_image(obs: Observation) -> rr.Image:
    return rr.Image(obs.rgb, color_model="RGB")


def depth_image(obs: Observation) -> rr.DepthImage:
    """Depth in metres (meter=1.0); 0 marks invalid pixels."""
    return rr.DepthImage(obs.depth_m, meter=1.0)


def points3d(points: np.ndarray, colors: np.ndarray | None = None, radius_m: float = 0.002) -> rr.Points3D:
    """A point cloud (N, 3) with optional (N, 3) colours (uint8, or floats in [0, 1])."""
    return rr.Points3D(
        np.asarray(points, dtype=np.float32),
        colors=None if colors is None else np.asarray(colors),
        radii=float(radius_m),
    )


def grasp_strips(
    grasps: Grasps,
    colors: np.ndarray,
    radius_m: float,
    opening_m: float | None = None,
) -> rr.LineStrips3D:
    """Two strips per grasp (fingers + palm, stem), each coloured by its grasp's (N, 3) colour.

    ``opening_m`` draws every gripper at that opening instead of each grasp's width.
    """
    widths = grasps.width_m if opening_m is None else np.full(len(grasps), float(opening_m))
    fingers, stem = grasp_wireframes(grasps.T_world_grasp, widths)
    strips = [s.astype(np.float32) for pair in zip(fingers, stem, strict=True) for s in pair]
    return rr.LineStrips3D(strips, colors=np.repeat(np.asarray(colors), 2, axis=0), radii=float(radius_m))


def proposal_strips(
    grasps: Grasps, top_k: int, radius_m: float, opening_m: float | None = None
) -> rr.LineStrips3D | None:
    """The ``top_k`` best-scored grasps coloured by score (low to high); None if there are none."""
    order = np.argsort(-grasps.score, kind="stable")[: max(int(top_k), 0)]
    if len(order) == 0:
        return None
    shown = grasps[order]
    return grasp_strips(shown, score_colors(shown.score), radius_m, opening_m)


def chosen_strips(
    grasps: Grasps, index: int, radius_m: float, opening_m: float | None = None
) -> rr.LineStrips3D:
    """The executed grasp, highlighted and thicker."""
    if not 0 <= index < len(grasps):
        raise IndexError(f"chosen grasp {index} out of range for {len(grasps)} grasps")
    colors = np.array([CHOSEN_RGB], dtype=np.uint8)
    return grasp_strips(grasps[index], colors, radius_m * CHOSEN_RADIUS_SCALE, opening_m)


#: Opacity of a heat map drawn over the camera image (adjustable in the viewer).
HEATMAP_OPACITY = 0.6


def heatmap_image(values: np.ndarray, opacity: float = HEATMAP_OPACITY) -> rr.Image:
    """An (H, W) map in [0, 1] as an RGBA image on the score colormap, alpha rising with the
    value (cold pixels let the RGB through), drawn above the RGB."""
    v = np.clip(np.nan_to_num(np.asarray(values, dtype=np.float64)), 0.0, 1.0)
    if v.ndim != 2:
        raise ValueError(f"a heat map must be (H, W), got shape {v.shape}")
    rgb = score_colors(v.ravel(), 0.0, 1.0).reshape(*v.shape, 3)
    alpha = np.round(255.0 * np.sqrt(v)).astype(np.uint8)[..., None]
    rgba = np.concatenate([rgb, alpha], axis=-1)
    return rr.Image(rgba, color_model="RGBA", opacity=float(opacity), draw_order=1.0)


def spheres(
    centres: np.ndarray, radii_m: np.ndarray, scores: np.ndarray | None = None, line_radius_m: float = 0.0008
) -> rr.Ellipsoids3D:
    """Wireframe spheres (M, 3) centres, (M,) radii, coloured by an optional (M,) score in [0, 1]."""
    c = np.asarray(centres, dtype=np.float32).reshape(-1, 3)
    r = np.asarray(radii_m, dtype=np.float32).reshape(-1)
    if len(r) != len(c):
        raise ValueError(f"{len(c)} sphere centres but {len(r)} radii")
    colors = None if scores is None else score_colors(np.asarray(scores, dtype=np.float64), 0.0, 1.0)
    return rr.Ellipsoids3D(
        centers=c,
        half_sizes=np.repeat(r[:, None], 3, axis=1),
        colors=colors,
        line_radii=float(line_radius_m),
        fill_mode="MajorWireframe",
    )


def contact_arrows(
    positions: np.ndarray, normals: np.ndarray, forces_n: np.ndarray, m_per_n: float
) -> rr.Arrows3D:
    """Arrows from each contact (K, 3) along its unit normal (K, 3), length force (K,) x m_per_n."""
    p = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
    f = np.asarray(forces_n, dtype=np.float32).reshape(-1)
    vectors = np.asarray(normals, dtype=np.float32).reshape(-1, 3) * (f * float(m_per_n))[:, None]
    return rr.Arrows3D(
        origins=p,
        vectors=vectors,
        radii=0.0015,
        colors=np.tile(np.array([[255, 90, 20]], dtype=np.uint8), (len(p), 1)),
        labels=[f"{v:.1f} N" for v in f],
        show_labels=False,
    )
