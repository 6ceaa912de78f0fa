"""Training loss: the symmetric Chamfer distance between point sets (torch, differentiable)."""

from __future__ import annotations

import torch


def chamfer_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of the squared-distance Chamfer distance (the HOF loss).

    pred: (B, N, 3), target: (B, M, 3). Per sample: mean_i min_j |p_i - t_j|^2
    + mean_j min_i |p_i - t_j|^2. Returns a scalar in the squared units of the inputs.
    """
    if pred.ndim != 3 or target.ndim != 3 or pred.shape[-1] != 3 or target.shape[-1] != 3:
        raise ValueError(f"chamfer_loss expects (B, N, 3) and (B, M, 3), got {tuple(pred.shape)} "
                         f"and {tuple(target.shape)}")
    d2 = torch.cdist(pred, target).square()  # (B, N, M)
    return (d2.amin(2).mean(1) + d2.amin(1).mean(1)).mean()
