"""Extra layers a detector hands to a recording: what it saw and thought.

Any detector may define ``debug_layers(obs) -> Sequence[HeatmapLayer | SpheresLayer]``,
called after its ``detect``; :func:`detector_layers` uses it. For HGGD (a detector with a
``last_inference`` :class:`~hggd_sim.detectors.hggd.model.InferenceTrace`) the layers are
built here: the GHM heat map over the image and the NMG regions as spheres. This module
imports neither rerun nor torch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hggd_sim.render.observation import Observation


@dataclass(frozen=True)
class HeatmapLayer:
    """An image-space map in [0, 1] drawn over the camera image.

    Attributes:
        name: the layer's name (its entity is ``world/camera/<name>``).
        values: (h, w) float in [0, 1], any resolution (it is resized to the image).
    """

    name: str
    values: np.ndarray


@dataclass(frozen=True)
class SpheresLayer:
    """Spheres in the world, e.g. the regions a detector looked at.

    Attributes:
        name: the layer's name (its entity is ``world/detector/<name>``).
        centres_world: (M, 3) world frame, metres.
        radii_m: (M,) metres.
        scores: (M,) a value per sphere in [0, 1] (colour and hover), or None.
    """

    name: str
    centres_world: np.ndarray
    radii_m: np.ndarray
    scores: np.ndarray | None = None


Layer = HeatmapLayer | SpheresLayer


def detector_layers(detector: object, obs: Observation) -> list[Layer]:
    """The layers of ``detector``'s last call on ``obs``; empty for a detector without any."""
    own = getattr(detector, "debug_layers", None)
    if callable(own):
        return list(own(obs))
    trace = getattr(detector, "last_inference", None)
    if trace is not None and getattr(trace, "heat_logits", None) is not None:
        return hggd_layers(trace, obs.T_world_camera)
    return []


def sigmoid(x: np.ndarray) -> np.ndarray:
    """The logistic function, without overflow warnings for large |x|."""
    x = np.asarray(x, dtype=np.float64)
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def hggd_layers(trace: object, T_world_camera: np.ndarray) -> list[Layer]:
    """HGGD's GHM heat map (``ghm_heatmap``) and its NMG regions (``nmg_regions``).

    Args:
        trace: an :class:`~hggd_sim.detectors.hggd.model.InferenceTrace` (heat logits
            (h, w); region centres (R, 3) camera frame, radii (R,), centre heat (R,)).
        T_world_camera: (4, 4) the observation's camera pose.
    """
    layers: list[Layer] = [HeatmapLayer("ghm_heatmap", sigmoid(trace.heat_logits).astype(np.float32))]
    if trace.centre_m is not None:
        T = np.asarray(T_world_camera, dtype=np.float64)
        centres = np.asarray(trace.centre_m, dtype=np.float64).reshape(-1, 3)
        radii = np.asarray(trace.radius_m, dtype=np.float64).reshape(-1)
        if len(radii) != len(centres):
            raise ValueError(f"{len(centres)} region centres but {len(radii)} radii")
        heat = None if trace.heat is None else np.asarray(trace.heat, dtype=np.float64).reshape(-1)
        layers.append(SpheresLayer("nmg_regions", centres @ T[:3, :3].T + T[:3, 3], radii, heat))
    return layers


def resize_to(values: np.ndarray, height: int, width: int) -> np.ndarray:
    """(h, w) values resampled bilinearly to (height, width) float32 (pixel centres aligned)."""
    v = np.asarray(values, dtype=np.float32)
    if v.ndim != 2:
        raise ValueError(f"a heat map must be (h, w), got shape {v.shape}")
    if v.shape == (height, width):
        return v
    ys = (np.arange(height) + 0.5) * v.shape[0] / height - 0.5
    xs = (np.arange(width) + 0.5) * v.shape[1] / width - 0.5
    y0 = np.clip(np.floor(ys).astype(int), 0, v.shape[0] - 1)
    x0 = np.clip(np.floor(xs).astype(int), 0, v.shape[1] - 1)
    y1, x1 = np.minimum(y0 + 1, v.shape[0] - 1), np.minimum(x0 + 1, v.shape[1] - 1)
    wy = np.clip(ys - y0, 0.0, 1.0)[:, None]
    wx = np.clip(xs - x0, 0.0, 1.0)[None, :]
    top = v[y0][:, x0] * (1 - wx) + v[y0][:, x1] * wx
    bottom = v[y1][:, x0] * (1 - wx) + v[y1][:, x1] * wx
    return (top * (1 - wy) + bottom * wy).astype(np.float32)


def check_layers(layers: Sequence[object]) -> None:
    """Raise TypeError naming the first entry that is not a known layer type."""
    for i, layer in enumerate(layers):
        if not isinstance(layer, HeatmapLayer | SpheresLayer):
            kind = type(layer).__name__
            raise TypeError(f"debug layer {i} is a {kind}, not a HeatmapLayer or SpheresLayer")
