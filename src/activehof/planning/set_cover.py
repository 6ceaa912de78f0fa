"""The set-cover baseline: the exact minimum number of views reaching alpha (a true lower bound).

Partial set cover as an integer program (scipy.optimize.milp, HiGHS inside): a binary x_j per
candidate view, a binary y_m per voxel of the true surface, y_m <= sum of the x_j whose view sees
voxel m, sum y >= alpha |X|, the first view fixed to 1 (it is already taken); minimise sum x.
Voxels and visibility are exactly the oracle's, on the same candidates, so the oracle's greedy
count can never be below this one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import sparse
from scipy.optimize import Bounds, LinearConstraint, milp

from activehof.capture.sensor import Observation
from activehof.planning.base import UnreachableCoverageError, check_alpha, check_candidates
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.oracle import OraclePlanner


def required_count(alpha: float, n_elements: int) -> int:
    """Elements to cover for a fraction alpha: ceil(alpha * n), robust to rounding."""
    return min(n_elements, math.ceil(alpha * n_elements - 1e-9))


def min_partial_cover(sees: np.ndarray, alpha: float, required: Sequence[int] = (),
                      time_limit: float = 60.0) -> list[int]:
    """Smallest set of views covering at least ``alpha`` of the elements, exactly.

    sees: (n, M) bool, view j sees element m. required: views that must be in the set.
    Returns the chosen view indices, sorted. Raises :class:`UnreachableCoverageError` when all
    n views together cover less than alpha, and RuntimeError if HiGHS finds no optimum within
    ``time_limit`` seconds.
    """
    alpha = check_alpha(alpha)
    sees = np.asarray(sees, dtype=bool)
    n, m = sees.shape
    need = required_count(alpha, m)
    reachable = int(sees.any(axis=0).sum())
    if reachable < need:
        raise UnreachableCoverageError(
            f"coverage {alpha:.3f} is unreachable: all {n} candidate views together see "
            f"{reachable / max(m, 1):.3f} of the surface; lower alpha or add candidates")
    # Variables: x (n views) then y (m elements).
    cost = np.concatenate([np.ones(n), np.zeros(m)])
    link = sparse.hstack([-sparse.csr_matrix(sees.T.astype(float)), sparse.identity(m)])
    total = sparse.csr_matrix(np.concatenate([np.zeros(n), np.ones(m)])[None, :])
    constraints = [LinearConstraint(link, -np.inf, 0.0), LinearConstraint(total, need, np.inf)]
    lower = np.zeros(n + m)
    lower[list(required)] = 1.0
    result = milp(cost, constraints=constraints, integrality=np.ones(n + m),
                  bounds=Bounds(lower, np.ones(n + m)), options={"time_limit": time_limit})
    if result.status != 0 or result.x is None:
        raise RuntimeError(f"set cover: HiGHS found no proven optimum ({result.message}); "
                           "use fewer candidates or a coarser voxel grid")
    return sorted(int(j) for j in np.nonzero(result.x[:n] > 0.5)[0])


def greedy_order(sees: np.ndarray, chosen: Sequence[int], start: Sequence[int]) -> list[int]:
    """The views ``chosen`` minus ``start``, ordered by largest marginal gain first."""
    covered = np.asarray(sees, bool)[list(start)].any(axis=0)
    left, order = [j for j in chosen if j not in start], []
    while left:
        gains = [int((sees[j] & ~covered).sum()) for j in left]
        best = left.pop(int(np.argmax(gains)))
        order.append(best)
        covered |= sees[best]
    return order


class SetCoverPlanner(OraclePlanner):
    """Plays back the exact minimum view set for alpha over a fixed candidate set.

    The plan is solved at the first ``next_view`` call over [first view] + candidates; every
    later call must pass the same candidates. Once the plan is used up (the voxel coverage has
    reached alpha) it continues greedily, like the oracle.
    """

    name = "set-cover"

    def __init__(self, ground_truth: GroundTruth, alpha: float, resolution: int = 24,
                 visibility: str = "exact", time_limit: float = 60.0):
        super().__init__(ground_truth, resolution, visibility)
        self.alpha = check_alpha(alpha)
        self.time_limit = time_limit
        self.plan: list[int] | None = None
        self._candidates: np.ndarray | None = None

    def reset(self, observation: Observation) -> None:
        super().reset(observation)
        self.plan, self._candidates = None, None

    def next_view(self, candidates: np.ndarray) -> int:
        if self.state is None:
            raise RuntimeError("set-cover: call reset(first_observation) before next_view")
        candidates = check_candidates(candidates)
        if self._candidates is None:
            self._solve(candidates)
        elif not np.array_equal(candidates, self._candidates):
            raise ValueError("set-cover plans once over a fixed candidate set; pass the same "
                             "candidates every step (FixedCandidates)")
        if self.plan:
            return self.plan.pop(0)
        return super().next_view(candidates)

    def _solve(self, candidates: np.ndarray) -> None:
        poses = np.concatenate([self.poses[0][None], candidates])
        sees = self.state.view_voxels(self._visibility(self.points, poses)) & self.state.target
        chosen = min_partial_cover(sees, self.alpha, required=[0], time_limit=self.time_limit)
        self.plan = [j - 1 for j in greedy_order(sees, chosen, start=[0])]
        self._candidates = candidates.copy()
