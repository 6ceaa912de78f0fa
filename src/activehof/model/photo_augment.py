"""Augmenting the training renders toward real photographs (``TrainConfig.real_augment``).

The renders are clean: exact masks, one exposure, no blur or noise. Real masked photographs
(the temple, a robot's camera) differ in all of these, and the shipped model, trained on clean
renders only, predicts a blob from them (docs/captures.md). Each masked image (V, 3, S, S) in
[0, 1], black background, gets with ``strength`` s in (0, 1]:

* **exposure and white balance**: a gain 2^N(0, 0.5 s) and per-channel gains in 1 +- 0.15 s;
* **lighting and shadows**: a linear shading ramp across the image (a light from one side),
  up to 40 % s darker on one edge;
* **blur and noise**: a Gaussian blur of sigma up to 1.0 s pixels, Gaussian noise of std up to
  0.03 s;
* **mask errors**: with probability s / 2 each, the mask eroded or dilated by a pixel (the
  dilated fringe dark grey: a shadow left in), and holes (up to 3 squares of S / 10 inside the
  object blacked out).

Intrinsics jitter is ``TrainConfig.scale_jitter`` / ``shift_jitter`` (a zoom is a focal-length
change, a shift a principal-point change). All draws come from the numpy Generator, so a batch
is a pure function of it, as the rest of the training augmentation.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F


def _gaussian_blur(img: torch.Tensor, sigma: float) -> torch.Tensor:
    """(3, S, S) image blurred by a separable Gaussian of ``sigma`` pixels (3-sigma kernel)."""
    radius = max(1, int(np.ceil(3 * sigma)))
    x = torch.arange(-radius, radius + 1, dtype=img.dtype)
    kernel = torch.exp(-0.5 * (x / sigma) ** 2)
    kernel = kernel / kernel.sum()
    out = F.conv2d(F.pad(img[:, None], (radius, radius, 0, 0), mode="replicate"),
                   kernel.view(1, 1, 1, -1))
    out = F.conv2d(F.pad(out, (0, 0, radius, radius), mode="replicate"),
                   kernel.view(1, 1, -1, 1))
    return out[:, 0]


def _mask_error(mask: torch.Tensor, rng: np.random.Generator, strength: float
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """(kept (1, S, S), fringe (1, S, S)): the mask after erosion / dilation / holes, and the
    pixels a dilation added (painted as a shadow)."""
    kept, fringe = mask, torch.zeros_like(mask)
    if rng.random() < strength / 2:
        if rng.random() < 0.5:  # erosion: the max-pool of the background
            kept = 1 - F.max_pool2d((1 - mask)[None], 3, 1, 1)[0]
        else:
            kept = F.max_pool2d(mask[None], 3, 1, 1)[0]
            fringe = kept - mask
    if rng.random() < strength / 2:
        size = kept.shape[-1]
        side = max(1, size // 10)
        rows, cols = np.nonzero(mask[0].numpy() > 0)
        for _ in range(int(rng.integers(1, 4)) if len(rows) else 0):
            i = int(rng.integers(len(rows)))
            r0, c0 = max(0, rows[i] - side // 2), max(0, cols[i] - side // 2)
            kept = kept.clone()
            kept[:, r0:r0 + side, c0:c0 + side] = 0
    return kept, fringe


def real_photo_augment(imgs: torch.Tensor, rng: np.random.Generator, strength: float
                       ) -> torch.Tensor:
    """Masked images (V, 3, S, S) in [0, 1] made to look more like real masked photographs
    (the module docstring lists what); ``strength`` 0 returns them unchanged."""
    if not 0.0 <= strength <= 1.0:
        raise ValueError(f"real_augment strength must be in [0, 1], got {strength}")
    if strength == 0:
        return imgs
    out = []
    s = strength
    size = imgs.shape[-1]
    ramp = torch.linspace(-1, 1, size, dtype=imgs.dtype)
    for img in imgs:
        mask = (img.sum(0, keepdim=True) > 0).to(img.dtype)
        gain = 2.0 ** rng.normal(0, 0.5 * s) * rng.uniform(1 - 0.15 * s, 1 + 0.15 * s, 3)
        img = img * torch.as_tensor(gain, dtype=img.dtype).view(3, 1, 1)
        angle = rng.uniform(0, 2 * np.pi)
        shade = 1 - 0.2 * s * rng.uniform() * (1 + np.cos(angle) * ramp[None, :]
                                                + np.sin(angle) * ramp[:, None])
        img = img * shade.clamp(0, 1)
        sigma = rng.uniform(0, 1.0 * s)
        if sigma > 0.2:
            img = _gaussian_blur(img, sigma)
        img = img + torch.as_tensor(rng.normal(0, rng.uniform(0, 0.03 * s), img.shape),
                                    dtype=img.dtype)
        kept, fringe = _mask_error(mask, rng, s)
        out.append((img.clamp(0, 1) * kept + 0.08 * fringe).clamp(0, 1))
    return torch.stack(out)
