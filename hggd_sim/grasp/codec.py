"""HGGD's image-space 7-tuple (u, v, theta, w, d, gamma, beta) <-> 6-DoF grasps.

Conventions (hggd-facts.md, "Label encoding"), with the camera in OpenCV axes (x right,
y down, z forward) and pixel coordinates as given by K (u = fx X / Z + s Y / Z + cx):

* (u, v): the projection of the grasp centre c (camera frame, c_z > 0).
* d: ``c_z - D(u, v)``, the centre's depth (along the camera z axis) minus the observed
  surface depth there; positive means behind the visible surface.
* w: the jaw width, kept both in metres and in pixels at the centre's depth,
  ``width_px = width_m * fx / c_z``. :func:`decode` uses the pixel width (the network's unit).
* Base frame R0(u, v, theta): approach x0 = r, the unit camera ray through (u, v); closing
  y0 = the unit vector perpendicular to r whose image direction at (u, v) is
  (cos theta, sin theta) in pixels (theta measured from +u towards +v); z0 = x0 cross y0.
* gamma, beta: the grasp's rotation is ``R = R0 Rz(gamma) Ry(beta)``, rotations about the
  gripper z then y axes. Hence the approach is
  ``cos(gamma) cos(beta) x0 + sin(gamma) cos(beta) y0 - sin(beta) z0`` and the closing axis
  ``cos(gamma) y0 - sin(gamma) x0``, whose image direction is theta again: theta is the
  in-image angle of the closing direction whatever gamma and beta are.
* Symmetry: R0(theta + pi) = R0(theta) Rx(pi), and Rx(pi) Rz(-gamma) Ry(-beta) =
  Rz(gamma) Ry(beta) Rx(pi), so (theta + pi, -gamma, -beta) is the symmetric twin of the
  grasp. Encoding wraps theta into [-pi/2, pi/2), negating gamma and beta when it shifts
  theta by an odd multiple of pi; it may therefore describe the twin of the input grasp.

Degenerate case: a closing axis along the camera ray has no image direction; there the
encoder picks y0 from the approach instead (theta and beta are then not unique).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from hggd_sim.transforms import invert


@dataclass(frozen=True)
class GraspTuples:
    """N grasps in HGGD's image-space encoding, for one camera.

    Attributes:
        u, v: (N,) projected centres, pixels.
        theta: (N,) in-image angle of the closing direction, radians.
        width_m: (N,) jaw width, metres.
        width_px: (N,) jaw width in pixels at the centre's depth.
        depth_offset_m: (N,) d = centre depth - observed surface depth, metres.
        gamma: (N,) rotation about the gripper z axis, radians.
        beta: (N,) rotation about the gripper y axis, radians.
    """

    u: np.ndarray
    v: np.ndarray
    theta: np.ndarray
    width_m: np.ndarray
    width_px: np.ndarray
    depth_offset_m: np.ndarray
    gamma: np.ndarray
    beta: np.ndarray

    def __len__(self) -> int:
        return len(self.u)

    def symmetric(self) -> GraspTuples:
        """The same grasps written as their twins: (theta + pi, -gamma, -beta), unwrapped."""
        return replace(self, theta=self.theta + np.pi, gamma=-self.gamma, beta=-self.beta)

    def wrapped(self) -> GraspTuples:
        """Theta wrapped into [-pi/2, pi/2) (see :func:`wrap_symmetric`)."""
        theta, gamma, beta = wrap_symmetric(self.theta, self.gamma, self.beta)
        return replace(self, theta=theta, gamma=gamma, beta=beta)


class DecodedGrasps(NamedTuple):
    """Attributes: T_world_grasp (N, 4, 4) and width_m (N,)."""

    T_world_grasp: np.ndarray
    width_m: np.ndarray


def wrap_symmetric(
    theta: np.ndarray, gamma: np.ndarray, beta: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wrap theta into [-pi/2, pi/2); negate gamma and beta where it moved by an odd pi."""
    theta = np.asarray(theta, dtype=np.float64)
    k = np.floor((theta + 0.5 * np.pi) / np.pi)
    sign = np.where(np.mod(k, 2.0) == 1.0, -1.0, 1.0)
    wrapped = theta - k * np.pi
    wrapped = np.where(wrapped >= 0.5 * np.pi, wrapped - np.pi, wrapped)  # rounding guard
    return wrapped, sign * np.asarray(gamma, float), sign * np.asarray(beta, float)


def project(points_camera: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (u, v), each (N,), of camera-frame points (N, 3) with z > 0."""
    uvw = np.asarray(points_camera, dtype=np.float64) @ np.asarray(K, dtype=np.float64).T
    return uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2]


def surface_depth_at(depth_m: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N,) depth image values at the nearest pixels to (u, v); 0 outside the image."""
    h, w = depth_m.shape
    col = np.rint(np.asarray(u, dtype=np.float64))
    row = np.rint(np.asarray(v, dtype=np.float64))
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    out = np.zeros(len(col))
    out[inside] = depth_m[row[inside].astype(int), col[inside].astype(int)]
    return out


def _rz(a: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _ry(a: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _base_frame(ray: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """(N, 3, 3) R0 = [ray, closing, ray x closing] as columns."""
    return np.stack([ray, closing, np.cross(ray, closing)], axis=-1)


def encode(
    T_world_grasp: np.ndarray,
    width_m: np.ndarray | float,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    surface_depth_m: np.ndarray | float,
) -> GraspTuples:
    """6-DoF grasps to HGGD 7-tuples in one camera (theta wrapped into [-pi/2, pi/2)).

    Args:
        T_world_grasp: (N, 4, 4) grasp frames, world.
        width_m: (N,) or scalar jaw widths, metres.
        K: (3, 3) intrinsics.
        T_world_camera: (4, 4) camera pose (OpenCV axes).
        surface_depth_m: (N,) or scalar observed depth at each grasp's (u, v)
            (:func:`surface_depth_at`).

    Raises:
        ValueError: if a grasp centre is not in front of the camera.
    """
    T_cam = invert(np.asarray(T_world_camera, dtype=np.float64)) @ np.asarray(T_world_grasp, float)
    T_cam = T_cam.reshape(-1, 4, 4)
    n = len(T_cam)
    K = np.asarray(K, dtype=np.float64)
    c, R = T_cam[:, :3, 3], T_cam[:, :3, :3]
    if np.any(c[:, 2] <= 0):
        raise ValueError(f"{np.count_nonzero(c[:, 2] <= 0)} grasp centres are not in front of the camera")
    u, v = project(c, K)
    ray = _unit(c)
    x, y = R[:, :, 0], R[:, :, 1]
    y_perp = y - np.einsum("ij,ij->i", y, ray)[:, None] * ray
    x_perp = x - np.einsum("ij,ij->i", x, ray)[:, None] * ray
    degenerate = np.linalg.norm(y_perp, axis=1) < 1e-9
    y0 = _unit(np.where(degenerate[:, None], x_perp, y_perp))
    # Image direction of y0 at c: d(u, v) ~ K2 (y0_xy - y0_z c_xy / c_z).
    duv = (y0[:, :2] - y0[:, 2:3] * c[:, :2] / c[:, 2:3]) @ K[:2, :2].T
    theta = np.arctan2(duv[:, 1], duv[:, 0])
    M = np.einsum("nji,njk->nik", _base_frame(ray, y0), R)  # R0^T R = Rz(gamma) Ry(beta)
    gamma = np.arctan2(-M[:, 0, 1], M[:, 1, 1])
    N_ = np.einsum("nji,njk->nik", _rz(gamma), M)  # = Ry(beta)
    beta = np.arctan2(N_[:, 0, 2], N_[:, 0, 0])
    theta, gamma, beta = wrap_symmetric(theta, gamma, beta)
    width = np.broadcast_to(np.asarray(width_m, dtype=np.float64), (n,)).copy()
    depth = np.broadcast_to(np.asarray(surface_depth_m, dtype=np.float64), (n,))
    return GraspTuples(u, v, theta, width, width * K[0, 0] / c[:, 2], c[:, 2] - depth, gamma, beta)


def decode(
    tuples: GraspTuples,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    surface_depth_m: np.ndarray | float,
) -> DecodedGrasps:
    """HGGD 7-tuples to 6-DoF grasps (any theta; width from ``width_px``).

    Args:
        tuples: N encoded grasps.
        K: (3, 3) intrinsics.
        T_world_camera: (4, 4) camera pose (OpenCV axes).
        surface_depth_m: (N,) or scalar observed depth at each (u, v), metres.
    """
    K = np.asarray(K, dtype=np.float64)
    K_inv = np.linalg.inv(K)
    n = len(tuples)
    depth = np.broadcast_to(np.asarray(surface_depth_m, dtype=np.float64), (n,))
    z = depth + tuples.depth_offset_m
    pixel = np.stack([tuples.u, tuples.v, np.ones(n)], axis=1) @ K_inv.T  # z component 1
    c = z[:, None] * pixel
    ray = _unit(c)
    m = np.stack([np.cos(tuples.theta), np.sin(tuples.theta), np.zeros(n)], axis=1) @ K_inv.T
    y0 = _unit(m - np.einsum("ij,ij->i", m, ray)[:, None] * ray)
    R = _base_frame(ray, y0) @ _rz(tuples.gamma) @ _ry(tuples.beta)
    T_cam = np.zeros((n, 4, 4))
    T_cam[:, :3, :3], T_cam[:, :3, 3], T_cam[:, 3, 3] = R, c, 1.0
    T_world = np.asarray(T_world_camera, dtype=np.float64) @ T_cam
    return DecodedGrasps(T_world, tuples.width_px * z / K[0, 0])


def encode_in_depth_image(
    T_world_grasp: np.ndarray,
    width_m: np.ndarray | float,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    depth_m: np.ndarray,
) -> GraspTuples:
    """:func:`encode`, reading each surface depth from a (H, W) depth image (0 = invalid)."""
    T_cam = invert(np.asarray(T_world_camera, dtype=np.float64)) @ np.asarray(T_world_grasp, float)
    u, v = project(T_cam.reshape(-1, 4, 4)[:, :3, 3], K)
    return encode(T_world_grasp, width_m, K, T_world_camera, surface_depth_at(depth_m, u, v))
