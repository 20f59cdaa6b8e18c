"""HGGD's losses (hggd-facts.md, "Losses"), each a scalar tensor.

* :func:`heatmap_loss`: penalty-reduced focal loss (CornerNet's), positives where the
  target is at least 0.99, negatives down-weighted by ``(1 - target)^4``, alpha 0.5 between
  the two, gamma 2, normalised by the positive count (at least 1);
* :func:`focal_loss`: sigmoid focal loss against soft targets t in [0, 1], for the theta
  classes and the anchors: ``w |t - p|^gamma (BCE(p, t) - H(t))`` with gamma 2 and
  ``w = alpha t + (1 - alpha)(1 - t)``, alpha 0.25 (RetinaNet's focal loss for hard
  targets; for soft ones the modulating factor |t - p| and the target entropy H(t)
  subtracted make it exactly 0 at p = t, as in GFL's quality focal loss); summed and
  divided by the number of positive targets (t > 0; at least 1) for the sparse theta
  classes, or averaged over regions (the sum over a region's anchors) for NMG;
* :func:`masked_smooth_l1`: smooth-L1 over the masked entries (0 when none is).

Total: ``heatmap + theta_cls + 5 (theta_offset + width + depth) + anchor + offset``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

WEIGHTS = {"heatmap": 1.0, "theta_cls": 1.0, "regression": 5.0, "anchor": 1.0, "offset": 1.0}


def heatmap_loss(logits: Tensor, target: Tensor, alpha: float = 0.5, gamma: float = 2.0) -> Tensor:
    """Penalty-reduced focal loss; logits and target of the same shape."""
    logits, target = logits.float(), target.float()
    p = torch.sigmoid(logits)
    log_p, log_q = F.logsigmoid(logits), F.logsigmoid(-logits)
    pos = target >= 0.99
    pos_loss = -((1 - p) ** gamma * log_p)[pos].sum()
    neg_loss = -(((1 - target) ** 4) * p**gamma * log_q)[~pos].sum()
    n_pos = pos.sum().clamp(min=1).float()
    return 2.0 * (alpha * pos_loss + (1 - alpha) * neg_loss) / n_pos


def focal_loss(
    logits: Tensor, target: Tensor, alpha: float = 0.25, gamma: float = 2.0, per_positive: bool = False
) -> Tensor:
    """Sigmoid focal loss with soft targets (see the module docstring)."""
    logits, target = logits.float(), target.float()
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    t = target.clamp(1e-6, 1 - 1e-6)
    entropy = -(t * t.log() + (1 - t) * (1 - t).log())
    weight = alpha * target + (1 - alpha) * (1 - target)
    loss = weight * (target - p).abs() ** gamma * (ce - entropy).clamp(min=0.0)
    if per_positive:
        return loss.sum() / (target > 0).sum().clamp(min=1).float()
    return loss.mean() * logits.shape[1]


def masked_smooth_l1(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Mean smooth-L1 over ``mask`` (broadcast over a trailing dimension of pred)."""
    if mask.sum() == 0:
        return pred.sum() * 0.0
    return F.smooth_l1_loss(pred.float()[mask], target.float()[mask])
