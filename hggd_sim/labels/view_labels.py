"""Per-view labels: the scene labels one camera can see, in HGGD's image-space encoding.

A scene label is kept for a view when

* its approach points away from the camera: ``approach . (centre - camera) > 0``;
* its centre projects inside the image, in front of the camera, on a valid depth pixel;
* its centre is visible there: with D the rendered depth at the centre's pixel and c_z the
  centre's camera depth, ``-front_tol_m <= c_z - D <= behind_m``. The centre sits inside
  the object, so it may lie up to ``behind_m`` (4 cm) behind the visible surface; a centre
  much farther behind is occluded by something else.

Kept labels are encoded by :func:`hggd_sim.grasp.codec.encode_in_depth_image` as
(u, v, theta, w, d, gamma, beta) plus score and object id. ``labels.npz`` holds one array
per field, each (N,):

* ``u``, ``v``: float64 pixels (float64 so the nearest pixel, hence the surface depth
  read back on decoding, is exactly the one used when encoding);
* ``theta``, ``gamma``, ``beta`` (radians), ``width_m``, ``width_px``, ``depth_offset_m``
  (metres), ``score``: float32;
* ``object_id``: int16, the scene object index.

Decoding with the view's ``camera.json`` and ``depth.npy`` (:meth:`ViewLabels.decode`)
gives back the 6-DoF grasps (or their symmetric twins, the same grasp).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hggd_sim.atomic import atomic_savez
from hggd_sim.grasp.codec import GraspTuples, decode, encode_in_depth_image, project, surface_depth_at
from hggd_sim.grasp.grasps import Grasps
from hggd_sim.transforms import invert

_FLOAT_FIELDS = ("theta", "width_m", "width_px", "depth_offset_m", "gamma", "beta")


@dataclass(frozen=True)
class ViewLabelConfig:
    """Visibility test of a label in one view.

    Attributes:
        behind_m: the centre may lie this far behind the observed surface (inside the object).
        front_tol_m: ... and this far in front of it (depth discretisation, thin parts).
    """

    behind_m: float = 0.04
    front_tol_m: float = 0.01


@dataclass(frozen=True)
class ViewLabels:
    """N labels of one view.

    Attributes:
        tuples: the encoded grasps (theta wrapped into [-pi/2, pi/2)).
        score: (N,) force-closure quality.
        object_id: (N,) int64 scene object index.
    """

    tuples: GraspTuples
    score: np.ndarray
    object_id: np.ndarray

    def __len__(self) -> int:
        return len(self.score)

    def decode(self, K: np.ndarray, T_world_camera: np.ndarray, depth_m: np.ndarray) -> Grasps:
        """The 6-DoF grasps (world frame), reading each surface depth from ``depth_m``."""
        surface = surface_depth_at(depth_m, self.tuples.u, self.tuples.v)
        T, width = decode(self.tuples, K, T_world_camera, surface)
        return Grasps(T, width, self.score.astype(np.float64), self.object_id.astype(np.int64))


def visible_mask(
    grasps: Grasps,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    depth_m: np.ndarray,
    config: ViewLabelConfig = ViewLabelConfig(),
) -> np.ndarray:
    """(N,) bool, the labels this view keeps (see the module docstring).

    Args:
        grasps: world-frame grasps.
        K: (3, 3) intrinsics; T_world_camera: (4, 4) OpenCV axes; depth_m: (H, W) metres, 0 invalid.
    """
    if len(grasps) == 0:
        return np.zeros(0, dtype=bool)
    eye = np.asarray(T_world_camera, dtype=np.float64)[:3, 3]
    away = np.einsum("ij,ij->i", grasps.approach, grasps.centers - eye) > 0.0
    c = (invert(np.asarray(T_world_camera, dtype=np.float64)) @ grasps.T_world_grasp)[:, :3, 3]
    front = c[:, 2] > 1e-6
    u = np.full(len(c), -1.0)
    v = np.full(len(c), -1.0)
    u[front], v[front] = project(c[front], K)
    surface = surface_depth_at(depth_m, u, v)  # 0 outside the image and on invalid pixels
    gap = c[:, 2] - surface
    seen = (surface > 0.0) & (gap >= -config.front_tol_m) & (gap <= config.behind_m)
    return away & front & seen


def view_labels(
    labels: Grasps,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    depth_m: np.ndarray,
    config: ViewLabelConfig = ViewLabelConfig(),
) -> ViewLabels:
    """Select the labels this view sees and encode them (order kept: best first)."""
    kept = labels[visible_mask(labels, K, T_world_camera, depth_m, config)]
    tuples = encode_in_depth_image(kept.T_world_grasp, kept.width_m, K, T_world_camera, depth_m)
    return ViewLabels(tuples, kept.score.copy(), kept.object_ids())


def write_view_labels(path: Path, labels: ViewLabels) -> Path:
    """Write ``labels.npz`` atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = labels.tuples
    arrays = {"u": t.u.astype(np.float64), "v": t.v.astype(np.float64)}
    arrays.update({k: np.asarray(getattr(t, k), dtype=np.float32) for k in _FLOAT_FIELDS})
    arrays["score"] = labels.score.astype(np.float32)
    arrays["object_id"] = labels.object_id.astype(np.int16)
    return atomic_savez(path, **arrays)


def read_view_labels(path: Path) -> ViewLabels:
    """Read a ``labels.npz`` written by :func:`write_view_labels` (fields as float64/int64)."""
    with np.load(Path(path)) as data:
        f = {k: data[k].astype(np.float64) for k in ("u", "v", *_FLOAT_FIELDS, "score")}
        object_id = data["object_id"].astype(np.int64)
    tuples = GraspTuples(
        f["u"], f["v"], f["theta"], f["width_m"], f["width_px"], f["depth_offset_m"], f["gamma"], f["beta"]
    )
    return ViewLabels(tuples, f["score"], object_id)
