"""Object masks for real photographs taken against a dark or uniform background.

A pixel is foreground when its brightest channel is above a threshold (Otsu's on the image's
brightest-channel histogram, or a given one); the largest connected component is kept and its
holes are filled (scipy.ndimage). Suits turntable and gantry captures on black cloth, like the
Middlebury temple; for a cluttered scene use masks of your own (``--masks``) or depth.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class BackgroundMaskConfig:
    """Settings of :func:`dark_background_mask` (recorded beside the masks)."""

    threshold: float | None = None
    """Brightest-channel threshold in 0..255; None: Otsu's threshold of each image."""
    min_threshold: float = 12.0
    """Lower bound on Otsu's threshold (a nearly black image would otherwise split its noise)."""
    opening: int = 1
    """Iterations of binary opening before the components are found (removes specks)."""

    def __post_init__(self) -> None:
        # A threshold outside the brightness range keeps (or drops) every pixel: a mask of the
        # whole image carves a hull that fills the carving cube.
        if self.threshold is not None and not 0 <= self.threshold < 255:
            raise ValueError(f"the mask threshold (--threshold) must be a brightness in [0, 255), "
                             f"got {self.threshold:g}")
        if not 0 <= self.min_threshold < 255 or self.opening < 0:
            raise ValueError(f"BackgroundMaskConfig: min_threshold must be in [0, 255) and "
                             f"opening at least 0, got {self.min_threshold:g}, {self.opening}")

    def to_dict(self) -> dict:
        return asdict(self)


def dark_background_mask(rgb: np.ndarray, config: BackgroundMaskConfig | None = None
                         ) -> np.ndarray:
    """(H, W) bool object mask of an (H, W, 3) uint8 photograph on a dark background."""
    from skimage.filters import threshold_otsu

    cfg = config or BackgroundMaskConfig()
    value = rgb.max(axis=2).astype(np.float32)
    if cfg.threshold is not None:
        threshold = cfg.threshold
    else:
        threshold = max(cfg.min_threshold, float(threshold_otsu(value)) if np.ptp(value) else 255)
    fg = value > threshold
    if cfg.opening:
        fg = ndimage.binary_opening(fg, iterations=cfg.opening)
    labels, count = ndimage.label(fg)
    if count == 0:
        return np.zeros(fg.shape, dtype=bool)
    sizes = ndimage.sum_labels(fg, labels, index=np.arange(1, count + 1))
    return ndimage.binary_fill_holes(labels == 1 + int(np.argmax(sizes)))
