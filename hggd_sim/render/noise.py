"""A depth-sensor noise model, off by default (for robustness studies).

Applied in this order, each with its own setting:
1. multiplicative noise, depth * Gamma(k, 1/k) (GIGA uses k = 1000: about 3 % std);
2. spatially correlated additive noise: a Gaussian field of std ``correlated_std_m``,
   drawn on a coarse grid of ``correlated_cell_px`` pixels and bilinearly upsampled;
3. dropout at depth edges: pixels within ``edge_width_px`` of a jump larger than
   ``edge_jump_m`` are set invalid (0) with probability ``edge_dropout``;
4. random dropout of any pixel with probability ``random_dropout``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hggd_sim.errors import ConfigError


@dataclass(frozen=True)
class DepthNoise:
    enabled: bool = False
    gamma_shape: float = 1000.0
    correlated_std_m: float = 0.002
    correlated_cell_px: int = 16
    edge_jump_m: float = 0.01
    edge_width_px: int = 2
    edge_dropout: float = 0.5
    random_dropout: float = 0.002

    def validate(self) -> None:
        for name in ("edge_dropout", "random_dropout"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError("", name, f"must be a probability in [0, 1], got {getattr(self, name)}")
        if self.gamma_shape <= 0 or self.correlated_cell_px < 1:
            raise ConfigError("", "gamma_shape", "gamma_shape and correlated_cell_px must be positive")

    def apply(self, depth_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy copy of ``depth_m`` ((H, W) float32, 0 = invalid); the input is untouched."""
        if not self.enabled:
            return depth_m.copy()
        h, w = depth_m.shape
        valid = depth_m > 0
        noisy = depth_m.astype(np.float64)
        noisy *= rng.gamma(self.gamma_shape, 1.0 / self.gamma_shape, size=(h, w))
        if self.correlated_std_m > 0:
            gh = h // self.correlated_cell_px + 2
            gw = w // self.correlated_cell_px + 2
            coarse = rng.normal(0.0, self.correlated_std_m, size=(gh, gw)).astype(np.float32)
            noisy += cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR)
        drop = np.zeros((h, w), dtype=bool)
        if self.edge_dropout > 0:
            d = depth_m.astype(np.float32)
            jump = np.zeros((h, w), dtype=bool)
            jump[:, 1:] |= np.abs(np.diff(d, axis=1)) > self.edge_jump_m
            jump[1:, :] |= np.abs(np.diff(d, axis=0)) > self.edge_jump_m
            size = 2 * self.edge_width_px + 1
            near_edge = cv2.dilate(jump.astype(np.uint8), np.ones((size, size), np.uint8)) > 0
            drop |= near_edge & (rng.random((h, w)) < self.edge_dropout)
        if self.random_dropout > 0:
            drop |= rng.random((h, w)) < self.random_dropout
        noisy[~valid | drop] = 0.0
        return np.clip(noisy, 0.0, None).astype(np.float32)
