"""A RealSense-like depth noise model for simulated depth images.

Stereo depth error grows with the square of the distance (the disparity is quantised):
sigma(z) = sigma_coeff * z^2, with sigma_coeff ~ 1.5 mm / m^2 for a D435 at its default baseline.
Readings drop out at depth discontinuities (stereo matching fails at silhouettes) and at random
pixels, and the output is quantised to the sensor's depth unit (1 mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class DepthNoise:
    """Parameters of the depth noise model (defaults: a D435 at 0.3–1 m)."""

    sigma_coeff: float = 0.0015
    """Standard deviation per squared metre of depth (metres / m^2)."""
    edge_dropout: float = 0.5
    """Probability of losing a reading next to a depth jump."""
    edge_jump: float = 0.02
    """Depth difference to a neighbour (metres) that counts as a discontinuity."""
    random_dropout: float = 0.005
    """Probability of losing any other reading."""
    quantization: float = 0.001
    """Depth unit of the sensor in metres."""

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of a (H, W) z-depth image (0 = no reading stays 0)."""
        valid = depth > 0
        noisy = depth + rng.normal(size=depth.shape) * self.sigma_coeff * depth**2
        big = np.where(valid, depth, np.inf)
        local_min = ndimage.minimum_filter(big, size=3)
        local_max = ndimage.maximum_filter(np.where(valid, depth, 0.0), size=3)
        jump = ((depth - local_min) > self.edge_jump) | ((local_max - depth) > self.edge_jump)
        edge = valid & (jump | (ndimage.minimum_filter(valid.astype(np.uint8), size=3) == 0))
        drop = (edge & (rng.random(depth.shape) < self.edge_dropout)) | (
            rng.random(depth.shape) < self.random_dropout)
        if self.quantization > 0:
            noisy = np.round(noisy / self.quantization) * self.quantization
        return np.where(valid & ~drop, noisy, 0.0).astype(np.float32)
