"""HGGD's numbers (hggd-facts.md) and the switches of the paper's ablation study."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from hggd_sim.errors import ConfigError


@dataclass(frozen=True)
class ModelConfig:
    """What the network is; stored in every checkpoint.

    Attributes:
        height, width: network input size, pixels (HGGD: 360 x 640).
        cell_px: side of a grid cell of the attribute heads, pixels (HGGD: 8).
        theta_bins: k_a, the oriented theta anchors per cell (HGGD: 6 over pi).
        k_r: anchors per angle for gamma and for beta (HGGD: 7, so 49 classes).
        group_points: N_g, points per local region after farthest-point sampling.
        min_region_points: regions with at most this many scene points are dropped.
        scene_points: the scene cloud is randomly subsampled to this many points.
        feature_dim: channels of the GHM's semantic grid feature.
        fusion_neighbours: grid pixels each local point takes features from.
        depth_scale_m: the depth-offset unit (dz = 1 means 40 mm).
        width_unit_px: the width unit at 640-px scale (w = 50 px * exp(dw)).
        offset_scale_m: the centre-refinement unit (offset 1 means 2 cm).
        local_radius_m: labels within this distance of a region centre are its targets.
        soft_label_tau: anchor soft label = clip(1 - d / tau, 0, 1), d = 1 - |q_anchor . q_label|.
        fusion: semantic-to-point fusion (ablation: off).
        multi_label: soft multi-label anchor targets with focal loss (ablation: one-hot
            nearest anchor with cross-entropy).
        anchor_shift: anchors move to the data during training (ablation: fixed uniform).
    """

    height: int = 360
    width: int = 640
    cell_px: int = 8
    theta_bins: int = 6
    k_r: int = 7
    group_points: int = 512
    min_region_points: int = 32
    scene_points: int = 25600
    feature_dim: int = 32
    fusion_neighbours: int = 8
    depth_scale_m: float = 0.04
    width_unit_px: float = 50.0
    offset_scale_m: float = 0.02
    local_radius_m: float = 0.02
    soft_label_tau: float = 0.1
    fusion: bool = True
    multi_label: bool = True
    anchor_shift: bool = True

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(rows, cols) of the attribute grid (45 x 80 for 360 x 640)."""
        return self.height // self.cell_px, self.width // self.cell_px

    @property
    def n_anchors(self) -> int:
        return self.k_r * self.k_r

    def validate(self) -> None:
        if self.height % self.cell_px or self.width % self.cell_px:
            raise ConfigError("", "height/width", f"must be multiples of cell_px={self.cell_px}")
        if self.height % 8 or self.width % 8:
            raise ConfigError("", "height/width", "must be multiples of 8")
        if self.k_r < 2 or self.theta_bins < 2:
            raise ConfigError("", "k_r/theta_bins", "must be at least 2")
        if self.group_points < 8:
            raise ConfigError("", "group_points", "must be at least 8")

    def to_json(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_json(table: dict) -> ModelConfig:
        known = {f for f in ModelConfig.__dataclass_fields__}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ConfigError("checkpoint", unknown[0], "is not a field of ModelConfig")
        return ModelConfig(**table)


@dataclass(frozen=True)
class InferenceConfig:
    """How centres are chosen and grasps decoded at inference.

    Attributes:
        k_center: grid cells taken as grasp centres (HGGD: 48 at test).
        heat_threshold: centres whose blurred heat is at most this are dropped.
        blur_kernel: Gaussian blur of the sigmoid heatmap, pixels (odd).
        reject_px, reject_theta_deg: a centre within this distance and angle of a better one
            is dropped.
        top_anchors: anchors decoded per region (HGGD: 10).
        max_gamma_deg: grasps with |gamma| at or above this are dropped (HGGD: 60).
        heatmap_centres: centres from the heatmap (ablation: uniformly random valid pixels).
        centre_refine: add the predicted centre offsets (ablation: region centre only).
    """

    k_center: int = 48
    heat_threshold: float = 0.01
    blur_kernel: int = 9
    reject_px: float = 8.0
    reject_theta_deg: float = 30.0
    top_anchors: int = 10
    max_gamma_deg: float = 60.0
    heatmap_centres: bool = True
    centre_refine: bool = True

    def validate(self) -> None:
        if self.k_center < 1:
            raise ConfigError("", "k_center", "must be at least 1")
        if self.blur_kernel < 1 or self.blur_kernel % 2 == 0:
            raise ConfigError("", "blur_kernel", f"must be a positive odd number, got {self.blur_kernel}")
        if self.top_anchors < 1:
            raise ConfigError("", "top_anchors", "must be at least 1")


def initial_anchors(k_r: int) -> np.ndarray:
    """(k_r,) bin midpoints over (-pi/2, pi/2): for k_r = 7, (0, +-2/7, +-4/7, +-6/7) * pi/2."""
    return ((np.arange(k_r) + 0.5) / k_r * 2.0 - 1.0) * (np.pi / 2.0)
