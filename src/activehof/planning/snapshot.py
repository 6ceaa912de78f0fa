"""What a planner believed at one step of an episode, for the episode viewers (HTML, Rerun)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PlannerSnapshot:
    """The belief of a coverage planner after a view (world frame, metres).

    Planners that keep a point set and its voxels (Active-HOF, the oracle, set-cover) return one
    from ``snapshot()``; the episode runner adds the candidates and gains of the choice.
    """

    points: np.ndarray
    """(N, 3) the point set P planned on (the prediction, or the true surface for the oracle)."""
    covered_voxels: np.ndarray
    """(C, 3) centres of the voxels of X seen by the views so far."""
    uncovered_voxels: np.ndarray
    """(U, 3) centres of the voxels of X not seen yet."""
    voxel_size: float
    """Edge of a voxel, metres."""
    candidates: np.ndarray | None = None
    """(n, 3) centres of the candidate views this view was chosen from (None for the first)."""
    gains: np.ndarray | None = None
    """(n,) the planner's score of each candidate (newly covered voxels, or information gain)."""
