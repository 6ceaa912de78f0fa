"""Plan the whole cover, not one view: the minimum set cover, re-solved on the belief each step.

Greedy next-best-view is myopic. :class:`ReplannedCoverChoice` solves, at every step and on the
current belief, the smallest set of candidate views that together with the views already taken
covers alpha of X (:func:`~activehof.planning.set_cover.solve_partial_cover`: an integer program
with a time limit, the greedy cover as its bound and fallback), visits one view of it, and solves
again after the belief has taken in the new image. When the candidates together cannot reach
alpha, it covers as much as they can. The size of the cover is the planner's own
estimate of the views still needed (``views_left``), a number a robot user can act on.

Which view of the cover comes next: ``order="gain"`` the greedy counterpart's view when some
minimum cover contains it, else the cover's view with the largest new coverage;
``order="tour"`` the first of a short tour through the cover from the current camera
(:func:`short_tour`, angles between view directions), which shortens the camera's path.
"""

from __future__ import annotations

import numpy as np

from activehof.planning.base import check_alpha
from activehof.planning.greedy import CoveragePlanner, GreedyChoice
from activehof.planning.set_cover import CoverSolution, required_count, solve_partial_cover

COVER_ORDERS = ("gain", "tour")


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) angles in radians between unit vectors."""
    angles: np.ndarray = np.arccos(np.clip(a @ b.T, -1.0, 1.0))
    return angles


def short_tour(start: np.ndarray, directions: np.ndarray) -> list[int]:
    """An open tour from unit direction ``start`` (3,) through ``directions`` (n, 3): nearest
    neighbour, then 2-opt until no reversal shortens it. Returns the visiting order (indices)."""
    n = len(directions)
    if n <= 1:
        return list(range(n))
    points = np.concatenate([np.asarray(start, float)[None], directions])
    dist = _angles(points, points)
    order, left = [0], set(range(1, n + 1))
    while left:
        nxt = min(left, key=lambda j: dist[order[-1], j])
        order.append(nxt)
        left.remove(nxt)
    improved = True
    while improved:
        improved = False
        for i in range(1, n):
            for k in range(i + 1, n + 1):
                # Reverse order[i..k]: the edges (i-1, i) and (k, k+1) are replaced.
                after = dist[order[k], order[k + 1]] if k < n else 0.0
                new_after = dist[order[i], order[k + 1]] if k < n else 0.0
                delta = (dist[order[i - 1], order[k]] + new_after
                         - dist[order[i - 1], order[i]] - after)
                if delta < -1e-12:
                    order[i:k + 1] = order[i:k + 1][::-1]
                    improved = True
    return [j - 1 for j in order[1:]]


class ReplannedCoverChoice:
    """Visit the minimum cover of the rest of X, solved again at every step.

    alpha: the coverage target; time_limit: seconds per solve (then the best cover found, or the
    greedy one); order: "gain" or "tour" (module docstring). When the belief's X is already
    covered to alpha (or nothing the candidates see is left) but the episode goes on,
    ``fallback`` chooses: the greedy rule of the greedy counterpart (Active-HOF's spreads
    near-ties there, docs/planning.md), exact greedy by default.
    """

    def __init__(self, alpha: float, time_limit: float = 1.0, order: str = "gain",
                 fallback: GreedyChoice | None = None):
        if order not in COVER_ORDERS:
            raise ValueError(f"unknown cover order {order!r}; use one of {COVER_ORDERS}")
        if time_limit <= 0:
            raise ValueError(f"the solve time limit must be > 0 seconds, got {time_limit}")
        self.alpha, self.time_limit, self.order = check_alpha(alpha), float(time_limit), order
        self.fallback = fallback or GreedyChoice()
        self.last: CoverSolution | None = None
        """The cover solved at the last choice (None: none was needed or none exists)."""

    def reset(self) -> None:
        self.last = None

    def views_left(self) -> int | None:
        """Views of the last cover, the one about to be taken included (None: no cover)."""
        return None if self.last is None else len(self.last.views)

    def choose(self, planner: CoveragePlanner, candidates: np.ndarray,
               gains: np.ndarray) -> int:
        state, seen = planner.coverage(), planner.last_voxels
        assert seen is not None  # next_view sets it before choosing
        open_voxels = state.target & ~state.covered
        need = required_count(self.alpha, state.num_target) - state.num_covered
        self.last = None
        sees = seen[:, open_voxels]
        # Candidates that cannot reach alpha together: cover what they can reach.
        need = min(need, int(sees.any(axis=0).sum()))
        if need <= 0:
            return self.fallback.choose(planner, candidates, gains)
        self.last = solve_partial_cover(sees, need, time_limit=self.time_limit)
        views = self.last.views
        if self.order == "gain":
            return self._greedy_unless_it_costs_a_view(planner, candidates, gains, sees, need)
        # Every camera looks at W's centre: the optical axis is the view direction.
        return views[short_tour(planner.poses[-1][:3, 2], candidates[views, :3, 2])[0]]

    def _greedy_unless_it_costs_a_view(self, planner: CoveragePlanner, candidates: np.ndarray,
                                       gains: np.ndarray, sees: np.ndarray, need: int) -> int:
        """The greedy counterpart's view when a minimum cover contains it, else the view of the
        minimum cover with the largest gain.

        Minimum covers are rarely unique, and the belief is uncertain: leaving the greedy view
        only when the belief shows that taking it costs a view keeps the cover planner from
        trading a robust choice for an arbitrary one among equally small covers.
        """
        assert self.last is not None
        greedy = self.fallback.choose(planner, candidates, gains)
        if greedy in self.last.views:
            return greedy
        with_greedy = solve_partial_cover(sees, need, required=[greedy],
                                          time_limit=self.time_limit)
        if len(with_greedy.views) <= len(self.last.views):
            self.last = with_greedy
            return greedy
        return self.last.views[int(np.argmax(gains[self.last.views]))]
