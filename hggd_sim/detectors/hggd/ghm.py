"""GHM, the grasp heatmap model: a narrow ResNet-34 encoder-decoder on 4-channel RGB-D.

Input (B, 4, 360, 640): depth (metres minus the image's mean depth, clipped to [-1, 1]) then
R, G, B in [0, 1] (:func:`preprocess`). Encoder: a 7x7/2 stem with 8 channels and four
stages of basic residual blocks [3, 4, 6, 3] with 16/32/64/128 channels, each stage
stride 2, LeakyReLU, no max-pool. Decoder: five stride-2 transposed convolutions (kernel 4)
with BN + ReLU, 128-64-32-16-8-8 channels, each output added to the encoder feature of the
same size (cropped where 360 / 32 is not whole). Heads, each conv5x5 -> 32 -> BN -> ReLU ->
conv1x1:

* ``heatmap`` (B, 1, 360, 640): grasp-centre confidence logits at full resolution;
* on the 1/8 grid (B, k_a, 45, 80), one channel per theta anchor: ``theta_cls`` logits,
  ``theta_offset``, ``depth_offset`` and ``width_offset``;
* ``features`` (B, 32, 45, 80): the decoder's 1/8 map, detached, the semantic feature
  that NMG fuses onto its points.
"""

from __future__ import annotations

import numpy as np
from torch import Tensor, nn

from hggd_sim.detectors.hggd.model_config import ModelConfig

STAGE_BLOCKS = (3, 4, 6, 3)
STAGE_CHANNELS = (16, 32, 64, 128)
STEM_CHANNELS = 8


def preprocess(rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """(4, H, W) float32 network input: [depth - mean valid depth clipped to +-1, R, G, B].

    Args:
        rgb: (H, W, 3) uint8.
        depth_m: (H, W) float metres, 0 where invalid (left at 0 - mean: no hole filling).
    """
    depth = np.asarray(depth_m, dtype=np.float32)
    valid = depth > 0
    mean = float(depth[valid].mean()) if valid.any() else 0.0
    out = np.empty((4, *depth.shape), dtype=np.float32)
    out[0] = np.clip(depth - mean, -1.0, 1.0)
    out[1:] = np.moveaxis(np.asarray(rgb, dtype=np.float32), -1, 0) / 255.0
    return out


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with BN and a residual (strided 1x1 projection when needed)."""

    def __init__(self, c_in: int, c_out: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.act = nn.LeakyReLU(0.1, inplace=True)
        self.project = None
        if stride != 1 or c_in != c_out:
            self.project = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))

    def forward(self, x: Tensor) -> Tensor:
        skip = x if self.project is None else self.project(x)
        y = self.act(self.bn1(self.conv1(x)))
        return self.act(self.bn2(self.conv2(y)) + skip)


def _head(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, 32, 5, 1, 2, bias=False),
        nn.BatchNorm2d(32),
        nn.ReLU(inplace=True),
        nn.Conv2d(32, c_out, 1),
    )


def _crop_add(x: Tensor, skip: Tensor) -> Tensor:
    return x[..., : skip.shape[-2], : skip.shape[-1]] + skip


class GHM(nn.Module):
    """The grasp heatmap model (see the module docstring for the layout)."""

    def __init__(self, config: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        self.config = config
        self.stem = nn.Sequential(
            nn.Conv2d(4, STEM_CHANNELS, 7, 2, 3, bias=False),
            nn.BatchNorm2d(STEM_CHANNELS),
            nn.LeakyReLU(0.1, inplace=True),
        )
        stages, c = [], STEM_CHANNELS
        for n, c_out in zip(STAGE_BLOCKS, STAGE_CHANNELS):
            stages.append(
                nn.Sequential(BasicBlock(c, c_out, 2), *[BasicBlock(c_out, c_out, 1) for _ in range(n - 1)])
            )
            c = c_out
        self.stages = nn.ModuleList(stages)
        up_channels = (128, 64, 32, 16, 8, 8)
        self.up = nn.ModuleList(
            nn.Sequential(
                nn.ConvTranspose2d(a, b, 4, 2, 1, bias=False), nn.BatchNorm2d(b), nn.ReLU(inplace=True)
            )
            for a, b in zip(up_channels[:-1], up_channels[1:])
        )
        k = config.theta_bins
        self.heatmap = _head(8, 1)
        self.theta_cls = _head(32, k)
        self.theta_offset = _head(32, k)
        self.depth_offset = _head(32, k)
        self.width_offset = _head(32, k)
        # Heat starts near 0.01 everywhere (most pixels are not grasp centres).
        nn.init.constant_(self.heatmap[-1].bias, -4.6)
        nn.init.constant_(self.theta_cls[-1].bias, -4.6)

    def forward(self, x: Tensor) -> dict[str, Tensor]:
        """x: (B, 4, H, W) from :func:`preprocess`; returns the heads (module docstring)."""
        skips = [self.stem(x)]
        for stage in self.stages:
            skips.append(stage(skips[-1]))
        y = skips[-1]
        grid = None
        for i, up in enumerate(self.up):
            target = skips[-2 - i] if i < 4 else x
            y = up(y)
            y = _crop_add(y, skips[-2 - i]) if i < 4 else y[..., : target.shape[-2], : target.shape[-1]]
            if y.shape[1] == self.config.feature_dim and grid is None:
                grid = y  # the 1/8 map, 32 channels
        return {
            "heatmap": self.heatmap(y),
            "theta_cls": self.theta_cls(grid),
            "theta_offset": self.theta_offset(grid),
            "depth_offset": self.depth_offset(grid),
            "width_offset": self.width_offset(grid),
            "features": grid.detach(),
        }
