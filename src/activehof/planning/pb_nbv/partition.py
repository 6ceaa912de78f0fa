"""PB-NBV's global partitioning strategy: beta longitude sectors of the candidate views.

The view space is cut into ``beta`` equal sectors of longitude (azimuth about the view-space
centre, from world +x towards +y, docs/conventions.md). Until every sector holds a view taken,
the next view is chosen only in the sectors not scanned yet that border a scanned one (so the
scan moves on through neighbouring sectors and point-cloud registration keeps an overlap);
once all are scanned, any candidate may be chosen.
"""

from __future__ import annotations

import numpy as np


def sectors(positions: np.ndarray, center: np.ndarray, beta: int) -> np.ndarray:
    """(N,) int sector in [0, beta) of each camera centre (N, 3) about ``center`` (3,)."""
    if beta < 1:
        raise ValueError(f"beta must be >= 1 sector, got {beta}")
    d = np.asarray(positions, float).reshape(-1, 3) - np.asarray(center, float).reshape(3)
    azimuth = np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * np.pi)
    out: np.ndarray = np.minimum((azimuth / (2 * np.pi / beta)).astype(np.int64), beta - 1)
    return out


def allowed_sectors(scanned: set[int], beta: int) -> set[int]:
    """The sectors the next view may come from: every sector once all are scanned, else the
    unscanned neighbours (sector +- 1, cyclically) of the scanned ones."""
    if len(scanned) >= beta or not scanned:
        return set(range(beta))
    around = {(s + step) % beta for s in scanned for step in (-1, 1)}
    return around - scanned


def choose(scores: np.ndarray, candidate_sectors: np.ndarray, scanned: set[int], beta: int
           ) -> int:
    """Index of the best-scoring candidate among those in the allowed sectors.

    Falls back on any unscanned sector, then on every candidate, when the candidates offered
    hold none in the allowed sectors (a sparse random candidate set can miss a sector).
    """
    for allowed in (allowed_sectors(scanned, beta), set(range(beta)) - scanned):
        ok = np.isin(candidate_sectors, sorted(allowed))
        if ok.any():
            return int(np.flatnonzero(ok)[np.argmax(scores[ok])])
    return int(np.argmax(scores))
