"""NMG, the non-uniform multi-grasp generator: a PointNet over each local region.

Per region (N_g points in the centre's base frame R0, :mod:`.regions`):

* a 3x3 input transform (a small PointNet: 3-64-128-1024, max-pool, 512-256-9, identity
  at start) applied to the points;
* shared MLP 3 -> 64; with fusion, concatenated with the point's semantic feature (the max
  over its 8 nearest GHM grid cells, 32-d) -> 128 -> 1024; max-pool; FC 1024 -> 512 with
  LayerNorm, ReLU and dropout 0.3;
* a 3 -> 32 embedding of the 2-D grasp [theta, width / 50 px, depth shift / 40 mm]
  concatenated (544);
* two heads 544 -> 256 -> 49 anchor logits (k_r gamma anchors x k_r beta anchors, class
  ``a = i * k_r + j`` for (gamma_i, beta_j)) and 49 x 3 centre offsets (in R0, units of
  ``offset_scale_m``).

Anchors (:class:`Anchors`) start at the bin midpoints and, with anchor shifting on, move
towards the angles the training labels need: matched label angles are buffered; once more
than ``buffer_size`` have accumulated, one assignment + mean step is taken per angle (each
angle to its nearest anchor, each anchor to the mean of its angles, unchanged if it has
none) and the result averaged with the old anchors; the buffer is then cleared.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from hggd_sim.detectors.hggd.model_config import ModelConfig, initial_anchors


def _mlp1d(*channels: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(channels[:-1], channels[1:]):
        layers += [nn.Conv1d(a, b, 1, bias=False), nn.BatchNorm1d(b), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


class InputTransform(nn.Module):
    """PointNet's 3x3 input transform (T-Net), initialised to the identity."""

    def __init__(self) -> None:
        super().__init__()
        self.features = _mlp1d(3, 64, 128, 1024)
        self.fc = nn.Sequential(
            nn.Linear(1024, 512, bias=False),
            nn.BatchNorm1d(512),
            nn.ReLU(inplace=True),
            nn.Linear(512, 256, bias=False),
            nn.BatchNorm1d(256),
            nn.ReLU(inplace=True),
            nn.Linear(256, 9),
        )
        nn.init.zeros_(self.fc[-1].weight)
        nn.init.zeros_(self.fc[-1].bias)

    def forward(self, points: Tensor) -> Tensor:
        """points (R, 3, N) -> (R, 3, 3)."""
        g = self.features(points).amax(dim=2)
        return self.fc(g).view(-1, 3, 3) + torch.eye(3, device=points.device, dtype=points.dtype)


class Anchors(nn.Module):
    """The k_r gamma and k_r beta anchor angles (buffers, so they live in the checkpoint)."""

    def __init__(self, k_r: int, buffer_size: int = 20000) -> None:
        super().__init__()
        start = torch.as_tensor(initial_anchors(k_r), dtype=torch.float32)
        self.register_buffer("gamma", start.clone())
        self.register_buffer("beta", start.clone())
        self.buffer_size = buffer_size
        self._pending: list[np.ndarray] = []

    @property
    def k_r(self) -> int:
        return len(self.gamma)

    def angles(self) -> tuple[np.ndarray, np.ndarray]:
        """(49,) gamma and beta of every class ``a = i * k_r + j``."""
        g, b = self.gamma.detach().cpu().numpy(), self.beta.detach().cpu().numpy()
        return np.repeat(g, self.k_r).astype(np.float64), np.tile(b, self.k_r).astype(np.float64)

    def observe(self, gamma_beta: np.ndarray) -> bool:
        """Buffer matched label angles (M, 2); shift once enough are in. True if it shifted."""
        if len(gamma_beta):
            self._pending.append(np.asarray(gamma_beta, dtype=np.float64).reshape(-1, 2))
        if sum(len(p) for p in self._pending) <= self.buffer_size:
            return False
        data = np.concatenate(self._pending)
        self._pending.clear()
        for name, column in (("gamma", 0), ("beta", 1)):
            old = getattr(self, name).detach().cpu().numpy().astype(np.float64)
            new = shift_step(old, data[:, column])
            getattr(self, name).copy_(torch.as_tensor(new, dtype=torch.float32))
        return True


def shift_step(anchors: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """One anchor-shifting update: assign, take means, average with the old anchors (sorted)."""
    nearest = np.argmin(np.abs(angles[:, None] - anchors[None, :]), axis=1)
    new = anchors.copy()
    for i in range(len(anchors)):
        mine = angles[nearest == i]
        if len(mine):
            new[i] = mine.mean()
    return np.sort(0.5 * (anchors + new))


def fitting_error(anchors: np.ndarray, angles: np.ndarray) -> float:
    """Mean absolute distance of each angle to its nearest anchor, radians."""
    return float(np.abs(angles[:, None] - np.asarray(anchors)[None, :]).min(axis=1).mean())


class NMG(nn.Module):
    """The local grasp generator (see the module docstring)."""

    def __init__(self, config: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        self.config = config
        self.transform = InputTransform()
        self.mlp1 = _mlp1d(3, 64)
        fused = 64 + (config.feature_dim if config.fusion else 0)
        self.mlp2 = _mlp1d(fused, 128, 1024)
        self.global_fc = nn.Sequential(
            nn.Linear(1024, 512), nn.LayerNorm(512), nn.ReLU(inplace=True), nn.Dropout(0.3)
        )
        self.embed = nn.Sequential(nn.Linear(3, 32), nn.ReLU(inplace=True))
        n = config.n_anchors
        self.cls_head = nn.Sequential(nn.Linear(544, 256), nn.ReLU(inplace=True), nn.Linear(256, n))
        self.offset_head = nn.Sequential(nn.Linear(544, 256), nn.ReLU(inplace=True), nn.Linear(256, n * 3))
        self.anchors = Anchors(config.k_r)

    def forward(self, points: Tensor, semantic: Tensor | None, grasp2d: Tensor) -> tuple[Tensor, Tensor]:
        """Anchor logits (R, 49) and centre offsets (R, 49, 3).

        Args:
            points: (R, N_g, 3) region points in their R0 frames, metres.
            semantic: (R, N_g, 32) fused grid features (None without fusion).
            grasp2d: (R, 3) [theta rad, width px / 50, depth shift / 40 mm].
        """
        p = points.transpose(1, 2)  # (R, 3, N)
        p = torch.bmm(self.transform(p).transpose(1, 2), p)
        f = self.mlp1(p)
        if self.config.fusion:
            f = torch.cat([f, semantic.transpose(1, 2)], dim=1)
        g = self.global_fc(self.mlp2(f).amax(dim=2))
        h = torch.cat([g, self.embed(grasp2d)], dim=1)
        return self.cls_head(h), self.offset_head(h).view(-1, self.config.n_anchors, 3)


def _fold(
    linear_weight: Tensor, bn: nn.BatchNorm1d | None, bias: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """(W, b) of ``bn(x @ W^T + bias)`` as one affine map (eval-mode batch norm)."""
    w = linear_weight.reshape(linear_weight.shape[0], -1)
    b = bias if bias is not None else torch.zeros(w.shape[0], dtype=w.dtype, device=w.device)
    if bn is None:
        return w, b
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return w * scale[:, None], (b - bn.running_mean) * scale + bn.bias


def _folded_mlp(seq: nn.Sequential) -> list[tuple[Tensor, Tensor]]:
    """Fold each (conv1x1 | linear, batch norm, ReLU) triple of ``seq``."""
    mods = list(seq)
    out = []
    for i, m in enumerate(mods):
        if isinstance(m, (nn.Conv1d, nn.Linear)):
            bn = mods[i + 1] if i + 1 < len(mods) and isinstance(mods[i + 1], nn.BatchNorm1d) else None
            out.append(_fold(m.weight, bn, m.bias))
    return out


class FusedNMG:
    """NMG for inference: batch norms folded into their layers, point features channels-first.

    The same function as ``NMG.eval()`` (dropout off), written as matrix products over the
    (C, R * N_g) point features so that bfloat16 autocast runs them as plain GEMMs on the
    CPU, and each max-pool reduces contiguous memory. Built from a trained :class:`NMG`
    (the folded weights are copies: rebuild it after changing the weights).
    """

    def __init__(self, nmg: NMG) -> None:
        with torch.no_grad():
            fp32 = {
                "tnet_features": _folded_mlp(nmg.transform.features),
                "tnet_fc": _folded_mlp(nmg.transform.fc),
                "mlp1": _folded_mlp(nmg.mlp1),
                "mlp2": _folded_mlp(nmg.mlp2),
            }
            # bfloat16 copies made once, not cast on every call.
            bf16 = {k: [(w.bfloat16(), b.bfloat16()) for w, b in v] for k, v in fp32.items()}
        self.layers = {torch.float32: fp32, torch.bfloat16: bf16}
        self.global_fc = nmg.global_fc
        self.embed = nmg.embed
        self.cls_head = nmg.cls_head
        self.offset_head = nmg.offset_head
        self.fusion = nmg.config.fusion

    @staticmethod
    def _run(x: Tensor, layers: list[tuple[Tensor, Tensor]], last_relu: bool = True) -> Tensor:
        """x (C_in, M) -> (C_out, M) through the folded layers."""
        for i, (w, b) in enumerate(layers):
            x = torch.addmm(b[:, None], w, x)
            if last_relu or i < len(layers) - 1:
                x = torch.relu(x)
        return x

    #: Regions per block of :meth:`_run_pooled`: a block's 1024-wide output stays in cache
    #: (measured on this CPU: 24 -> 9 ms per 1024-wide layer for 48 regions).
    BLOCK_REGIONS = 12

    @staticmethod
    def _run_pooled(x: Tensor, layers: list[tuple[Tensor, Tensor]], regions: int) -> Tensor:
        """The MLP on x (C_in, R * N) then the max over each region's points: (R, C_out).

        Runs block by block of :attr:`BLOCK_REGIONS` regions. The last layer is pooled before
        its bias and ReLU: both are monotone per channel, so ``max_n relu(z_n + b) =
        relu(max_n z_n + b)``, which skips two passes over the largest tensor.
        """
        n = x.shape[1] // regions
        w, b = layers[-1]
        pooled = []
        for start in range(0, regions, FusedNMG.BLOCK_REGIONS):
            stop = min(regions, start + FusedNMG.BLOCK_REGIONS)
            h = FusedNMG._run(x[:, start * n : stop * n], layers[:-1])
            pooled.append(torch.mm(w, h).view(w.shape[0], stop - start, n).amax(dim=2))
        z = torch.cat(pooled, dim=1)
        return torch.relu(z.t() + b)

    @staticmethod
    def _linear(x: Tensor, layers: list[tuple[Tensor, Tensor]]) -> Tensor:
        """x (R, C_in) through folded fully connected layers, ReLU between them."""
        for i, (w, b) in enumerate(layers):
            x = torch.addmm(b, x, w.t())
            if i < len(layers) - 1:
                x = torch.relu(x)
        return x

    def __call__(self, points: Tensor, semantic: Tensor | None, grasp2d: Tensor) -> tuple[Tensor, Tensor]:
        r, n, _ = points.shape
        dtype = torch.bfloat16 if torch.is_autocast_enabled("cpu") else torch.float32
        layers = self.layers[dtype]
        cols = points.permute(2, 0, 1).reshape(3, r * n).to(dtype)
        g = self._run_pooled(cols, layers["tnet_features"], r)
        T = self._linear(g, layers["tnet_fc"]).view(r, 3, 3) + torch.eye(3, dtype=g.dtype, device=g.device)
        # NMG.forward applies T^T to points as columns: rows p^T T.
        p = torch.bmm(points.to(dtype), T.to(dtype))
        f = self._run(p.permute(2, 0, 1).reshape(3, r * n), layers["mlp1"])
        if self.fusion:
            f = torch.cat([f, semantic.permute(2, 0, 1).reshape(-1, r * n).to(f.dtype)], dim=0)
        g = self._run_pooled(f, layers["mlp2"], r)
        h = torch.cat([self.global_fc(g), self.embed(grasp2d.to(g.dtype))], dim=1)
        return self.cls_head(h), self.offset_head(h).view(r, -1, 3)
