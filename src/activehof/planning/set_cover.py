"""The set-cover baseline: the exact minimum number of views reaching alpha (a true lower bound).

Partial set cover as an integer program (scipy.optimize.milp, HiGHS inside): a binary x_j per
candidate view, a binary y_m per voxel of the true surface, y_m <= sum of the x_j whose view sees
voxel m, sum y >= alpha |X|, the first view fixed to 1 (it is already taken); minimise sum x.
Voxels and visibility are exactly the oracle's, on the same candidates, so the oracle's greedy
count can never be below this one. :class:`SetCoverChoice` is the choice rule that plays the
cover back in a :class:`~activehof.planning.greedy.CoveragePlanner` on the true surface.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.optimize import Bounds, LinearConstraint, milp

from activehof.planning.base import UnreachableCoverageError, check_alpha
from activehof.planning.choice import ChoiceContext, GreedyChoice


def required_count(alpha: float, n_elements: int) -> int:
    """Elements to cover for a fraction alpha: ceil(alpha * n), robust to rounding."""
    return min(n_elements, math.ceil(alpha * n_elements - 1e-9))


@dataclass(frozen=True)
class CoverSolution:
    """A partial set cover: the chosen views and how they were found."""

    views: list[int]
    """Chosen view indices, sorted."""
    optimal: bool
    """HiGHS proved the set minimal (False: the time limit hit first, the best cover found)."""
    seconds: float
    """Solve time."""


def greedy_partial_cover(sees: np.ndarray, need: int, required: Sequence[int] = ()) -> list[int]:
    """Views chosen by largest marginal gain until ``need`` elements are covered (the classic
    ln(M)-approximation; the incumbent bound of the exact solve). Assumes the need is
    reachable."""
    sees = np.asarray(sees, bool)
    chosen = list(required)
    covered = sees[chosen].any(axis=0) if chosen else np.zeros(sees.shape[1], bool)
    while int(covered.sum()) < need:
        gains = (sees & ~covered).sum(axis=1)
        gains[chosen] = -1
        best = int(np.argmax(gains))
        chosen.append(best)
        covered |= sees[best]
    return sorted(chosen)


def _elements(sees: np.ndarray, reduce: bool) -> tuple[np.ndarray, np.ndarray]:
    """The program's elements: (columns (m, n) bool, weights (m,)). reduce: the elements seen
    by exactly the same views merged into one, weighted by their count."""
    if not reduce:
        return sees.T, np.ones(sees.shape[1])
    columns, counts = np.unique(sees.T[sees.any(axis=0)], axis=0, return_counts=True)
    return columns, counts.astype(float)


def _milp_cover(sees: np.ndarray, need: int, required: Sequence[int], time_limit: float,
                elements: tuple[np.ndarray, np.ndarray], bound: int,
                forbid: Sequence[Sequence[int]] = ()) -> tuple[list[int] | None, bool]:
    """The integer program of :func:`solve_partial_cover` over ``elements`` (:func:`_elements`)
    with at most ``bound`` views and one no-good cut per ``forbid`` cover (fewer than all of its
    views). Returns (the views, sorted, or None when HiGHS found none; proven optimal)."""
    n = len(sees)
    columns, weights = elements
    m = len(columns)
    views_only = np.concatenate([np.ones(n), np.zeros(m)])
    link = sparse.hstack([-sparse.csr_matrix(columns.astype(float)), sparse.identity(m)])
    total = sparse.csr_matrix(np.concatenate([np.zeros(n), weights])[None, :])
    constraints = [LinearConstraint(link, -np.inf, 0.0), LinearConstraint(total, need, np.inf)]
    if bound < n:
        constraints.append(LinearConstraint(sparse.csr_matrix(views_only[None, :]), 0, bound))
    for views in forbid:
        cut = np.zeros(n + m)
        cut[list(views)] = 1.0
        constraints.append(LinearConstraint(sparse.csr_matrix(cut[None, :]), -np.inf,
                                            len(views) - 1))
    lower = np.zeros(n + m)
    lower[list(required)] = 1.0
    result = milp(views_only, constraints=constraints, integrality=np.ones(n + m),
                  bounds=Bounds(lower, np.ones(n + m)), options={"time_limit": time_limit})
    if result.x is None:
        return None, False
    return sorted(int(j) for j in np.nonzero(result.x[:n] > 0.5)[0]), result.status == 0


def _check_reachable(sees: np.ndarray, need: int) -> None:
    reachable = int(sees.any(axis=0).sum())
    if reachable < need:
        raise UnreachableCoverageError(
            f"coverage is unreachable: all {len(sees)} candidate views together see {reachable} "
            f"of the {need} elements needed; lower alpha or add candidates")


def solve_partial_cover(sees: np.ndarray, need: int, required: Sequence[int] = (),
                        time_limit: float = 60.0, reduce: bool = True) -> CoverSolution:
    """The fewest views (rows of sees (n, M) bool) that together cover ``need`` elements.

    An integer program (scipy.optimize.milp, HiGHS): binary x_j per view, binary y_m per
    element, y_m <= sum of the x_j that see m, sum y >= need, the ``required`` views fixed to 1,
    minimise sum x. reduce: elements seen by exactly the same views become one element weighted
    by their count, and sum x is bounded by the greedy cover's size (the same optimum, a much
    smaller program; False = the plain program, whose choice among equally small covers the
    set-cover baseline's recorded episodes pin). When the time limit ends the solve, the best
    cover HiGHS found is returned (``optimal`` False), else the greedy one. Raises
    :class:`UnreachableCoverageError` when all views together cover fewer than ``need``.
    """
    t0 = time.perf_counter()
    sees = np.asarray(sees, dtype=bool)
    _check_reachable(sees, need)
    # reduce: at most as many views as the greedy cover (the same optimum, a smaller search).
    bound = len(greedy_partial_cover(sees, need, required)) if reduce else len(sees)
    views, optimal = _milp_cover(sees, need, required, time_limit, _elements(sees, reduce),
                                 bound)
    if views is None:
        views = greedy_partial_cover(sees, need, required)
    return CoverSolution(views, optimal, time.perf_counter() - t0)


def other_covers(sees: np.ndarray, need: int, cover: Sequence[int], count: int,
                 time_limit: float = 1.0) -> list[list[int]]:
    """Up to ``count`` further covers of ``need`` elements, each as small as ``cover`` and
    different from it and from each other (no-good cuts, one solve each; the enumeration stops
    at the first solve that finds none). With a minimum ``cover`` they are the other minimum
    covers, to be compared on a second criterion (e.g. a tour's length)."""
    sees = np.asarray(sees, dtype=bool)
    _check_reachable(sees, need)
    elements = _elements(sees, reduce=True)  # one program for every solve, cuts added
    found: list[list[int]] = [sorted(cover)]
    for _ in range(count):
        views, _optimal = _milp_cover(sees, need, (), time_limit, elements, len(cover), found)
        if views is None:
            break
        found.append(views)
    return found[1:]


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
    solution = solve_partial_cover(sees, need, required, time_limit, reduce=False)
    if not solution.optimal:
        raise RuntimeError(f"set cover: HiGHS found no proven optimum within {time_limit} s; "
                           "use fewer candidates or a coarser voxel grid")
    return solution.views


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


class SetCoverChoice:
    """Plays back the exact minimum view set reaching ``alpha`` over a fixed candidate set.

    The cover is solved at the first ``choose`` over [first view] + candidates (every later call
    must pass the same candidates) and played largest-gain first; once it is used up (the voxel
    coverage has reached alpha) the greedy rule takes over.
    """

    def __init__(self, alpha: float, time_limit: float = 60.0):
        self.alpha, self.time_limit = check_alpha(alpha), float(time_limit)
        self.fallback = GreedyChoice()
        self.plan: list[int] | None = None
        self._candidates: np.ndarray | None = None

    def reset(self) -> None:
        self.plan, self._candidates = None, None

    def choose(self, context: ChoiceContext) -> int:
        candidates = context.candidates
        if self._candidates is None:
            self._solve(context)
        elif not np.array_equal(candidates, self._candidates):
            raise ValueError("set-cover plans once over a fixed candidate set; pass the same "
                             "candidates every step (FixedCandidates)")
        if self.plan:
            return self.plan.pop(0)
        return self.fallback.choose(context)

    def _solve(self, context: ChoiceContext) -> None:
        """The cover over [first view] + candidates, on the voxels each sees."""
        # The candidates' rows hold the open voxels only (ChoiceContext.view_voxels): the rest
        # is what the first view, which every cover holds, already covers.
        sees = np.concatenate([context.taken_voxels[:1], context.view_voxels]) & context.target
        chosen = min_partial_cover(sees, self.alpha, required=[0], time_limit=self.time_limit)
        self.plan = [j - 1 for j in greedy_order(sees, chosen, start=[0])]
        self._candidates = np.array(context.candidates)
