"""Training loss: the symmetric Chamfer distance between point sets (torch, differentiable).

:func:`chamfer_loss` finds each point's nearest neighbour without autograd and differentiates
only the distances of the matched pairs. The gradient of ``min_j d(p, t_j)`` is that of
``d(p, t_argmin)``, so this gives the loss and gradients of the dense formulation
(:func:`chamfer_loss_dense`: ``cdist`` -> square -> ``amin`` with autograd through the whole
(B, N, M) matrix) at a fraction of the cost: the backward pass touches B x (N + M) pairs instead
of B x N x M distances (`benchmarks/train_step.py` times both). Ties between equidistant
neighbours may be broken differently; they change neither the loss nor (almost surely) the
gradient.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

_NN_CHUNK_ELEMENTS = 1 << 25
"""Distance-matrix entries computed at once when matching (128 MiB in fp32)."""


def _check(pred: torch.Tensor, target: torch.Tensor) -> None:
    if pred.ndim != 3 or target.ndim != 3 or pred.shape[-1] != 3 or target.shape[-1] != 3:
        raise ValueError(f"chamfer_loss expects (B, N, 3) and (B, M, 3), got {tuple(pred.shape)} "
                         f"and {tuple(target.shape)}")
    if len(pred) != len(target):
        raise ValueError(f"chamfer_loss got {len(pred)} predictions but {len(target)} targets")


@torch.no_grad()
def nearest_neighbours(pred: torch.Tensor, target: torch.Tensor
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """Indices of the nearest target of each predicted point (B, N) and vice versa (B, M).

    On the CPU: scipy's KD-tree (3.5x faster than the argmin over a dense distance matrix for
    16 x 1024 x 1024, measured on 2 cores). On other devices: dense fp32 distances, a few
    samples of the batch at a time to bound the memory. Distances are always fp32, so that
    autocast cannot change the matching.
    """
    pred, target = pred.detach().float(), target.detach().float()
    if pred.device.type == "cpu":
        return _kdtree_neighbours(pred.numpy(), target.numpy())
    b, n, m = len(pred), pred.shape[1], target.shape[1]
    per_chunk = max(1, _NN_CHUNK_ELEMENTS // max(1, n * m))
    to_target, to_pred = [], []
    for i in range(0, b, per_chunk):
        d2 = torch.cdist(pred[i:i + per_chunk], target[i:i + per_chunk])  # (b', N, M)
        to_target.append(d2.argmin(2))
        to_pred.append(d2.argmin(1))
    return torch.cat(to_target), torch.cat(to_pred)


def _kdtree_neighbours(pred: np.ndarray, target: np.ndarray
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    workers = torch.get_num_threads()
    to_target, to_pred = [], []
    for p, t in zip(pred, target, strict=True):
        to_target.append(cKDTree(t).query(p, workers=workers)[1])
        to_pred.append(cKDTree(p).query(t, workers=workers)[1])
    return torch.from_numpy(np.stack(to_target)), torch.from_numpy(np.stack(to_pred))


def chamfer_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of the squared-distance Chamfer distance (the HOF loss).

    pred: (B, N, 3), target: (B, M, 3). Per sample: mean_i min_j |p_i - t_j|^2
    + mean_j min_i |p_i - t_j|^2. Returns a scalar in the squared units of the inputs, in fp32
    (or the inputs' precision if higher).
    """
    _check(pred, target)
    dtype = torch.promote_types(pred.dtype, torch.float32)
    pred, target = pred.to(dtype), target.to(dtype)
    to_target, to_pred = nearest_neighbours(pred, target)
    matched_t = torch.gather(target, 1, to_target[..., None].expand(-1, -1, 3))
    matched_p = torch.gather(pred, 1, to_pred[..., None].expand(-1, -1, 3))
    forward = (pred - matched_t).square().sum(-1).mean(1)
    backward = (matched_p - target).square().sum(-1).mean(1)
    return (forward + backward).mean()


def chamfer_loss_dense(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The same loss with autograd through the dense distance matrix (the first recipe's
    formulation; kept as the reference that :func:`chamfer_loss` is tested and timed against)."""
    _check(pred, target)
    d2 = torch.cdist(pred, target).square()  # (B, N, M)
    return (d2.amin(2).mean(1) + d2.amin(1).mean(1)).mean()
