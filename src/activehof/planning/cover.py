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
(:func:`tour_order`, angles between view directions), which shortens the camera's path;
``order="arm-tour"`` the same tour priced by the robot's joint-space motion (radians of arm
travel, what the robot experiment measures). With ``alternatives`` > 1 a tour order compares
several minimum covers (enumerated with no-good cuts) by the length of their tour and takes the
shortest: fewest views first, then the shortest path among them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Literal, get_args

import numpy as np

from activehof.planning.base import check_alpha
from activehof.planning.choice import ChoiceContext, GreedyChoice
from activehof.planning.set_cover import (
    CoverSolution,
    other_covers,
    required_count,
    solve_partial_cover,
)

CoverOrder = Literal["gain", "tour", "arm-tour"]
COVER_ORDERS: tuple[str, ...] = get_args(CoverOrder)
"""Which view of the cover comes next (module docstring); "arm-tour" needs a robot."""


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) angles in radians between unit vectors."""
    angles: np.ndarray = np.arccos(np.clip(a @ b.T, -1.0, 1.0))
    return angles


def tour_order(costs: np.ndarray) -> list[int]:
    """An open tour from node 0 through nodes 1..n of a cost matrix ``costs`` (n + 1, n + 1):
    nearest neighbour, then 2-opt until no reversal shortens it. Returns the visiting order of
    nodes 1..n as indices 0..n-1. Infinite costs (an unreachable move) count as very large."""
    n = len(costs) - 1
    if n <= 1:
        return list(range(n))
    finite = np.isfinite(costs)
    dist = np.where(finite, costs, 1e6 * (1.0 + np.where(finite, costs, 0.0).max()))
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


def tour_length(costs: np.ndarray, order: list[int]) -> float:
    """Cost of the open tour from node 0 through nodes 1..n in ``order`` (indices 0..n-1)."""
    nodes = [0, *(j + 1 for j in order)]
    return float(sum(costs[a, b] for a, b in zip(nodes[:-1], nodes[1:], strict=True)))


def angle_costs(current: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(n + 1, n + 1) angles between the view directions of the current camera pose (4, 4)
    and of poses (n, 4, 4). Every camera looks at W's centre: its optical axis (z) is the view
    direction."""
    axes = np.concatenate([np.asarray(current, float)[None, :3, 2], poses[:, :3, 2]])
    return _angles(axes, axes)


TourCosts = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(current camera pose (4, 4), poses (n, 4, 4)) -> move costs (n + 1, n + 1) between the
current pose (node 0) and the poses: :func:`angle_costs`, or a robot's joint-space costs
(:meth:`activehof.robot.RobotSensor.tour_costs`)."""


def check_cover_alternatives(order: str, alternatives: int) -> None:
    """Raise unless ``alternatives`` is >= 1 and, above 1, comes with a tour order (alternative
    covers are compared by the length of their tour; the gain order would ignore them)."""
    if alternatives < 1:
        raise ValueError(f"cover alternatives must be >= 1 cover, got {alternatives}")
    if alternatives > 1 and order == "gain":
        raise ValueError("cover alternatives are compared by the length of their tour: use "
                         "the cover order 'tour' (or 'arm-tour' on a robot) with them")


class ReplannedCoverChoice:
    """Visit the minimum cover of the rest of X, solved again at every step.

    alpha: the coverage target; time_limit: seconds per solve (then the best cover found, or the
    greedy one); order: one of :data:`COVER_ORDERS` (module docstring). With a tour order,
    ``tour_costs`` prices the moves (default :func:`angle_costs`; a robot's joint-space costs for
    "arm-tour") and ``alternatives`` > 1 compares that many minimum covers by the length of
    their tour from the current pose and visits the shortest (the cover-plus-tour objective:
    fewest views first, then the shortest path among them). When the belief's X is already
    covered to alpha (or nothing the candidates see is left) but the episode goes on,
    ``fallback`` chooses: the greedy rule of the greedy counterpart (Active-HOF's spreads
    near-ties there, docs/planning.md), exact greedy by default.
    """

    def __init__(self, alpha: float, time_limit: float = 1.0, order: str = "gain",
                 fallback: GreedyChoice | None = None, tour_costs: TourCosts | None = None,
                 alternatives: int = 1):
        if order not in COVER_ORDERS:
            raise ValueError(f"unknown cover order {order!r}; use one of {COVER_ORDERS}")
        if time_limit <= 0:
            raise ValueError(f"the solve time limit must be > 0 seconds, got {time_limit}")
        check_cover_alternatives(order, alternatives)
        if order == "arm-tour" and tour_costs is None:
            raise ValueError("the arm-tour cover order prices moves in joint space: it needs a "
                             "robot (a scene whose reach has tour_costs); use order 'tour'")
        self.alpha, self.time_limit, self.order = check_alpha(alpha), float(time_limit), order
        self.fallback = fallback or GreedyChoice()
        self.tour_costs: TourCosts = tour_costs or angle_costs
        self.alternatives = int(alternatives)
        self.last: CoverSolution | None = None
        """The cover solved at the last choice (None: none was needed or none exists)."""

    def reset(self) -> None:
        self.last = None

    def views_left(self) -> int | None:
        """Views of the last cover, the one about to be taken included (None: no cover)."""
        return None if self.last is None else len(self.last.views)

    def choose(self, context: ChoiceContext) -> int:
        open_voxels = context.open_voxels
        need = required_count(self.alpha, context.num_target) - context.num_covered
        self.last = None
        sees = context.view_voxels[:, open_voxels]
        # Candidates that cannot reach alpha together: cover what they can reach.
        need = min(need, int(sees.any(axis=0).sum()))
        if need <= 0:
            return self.fallback.choose(context)
        self.last = solve_partial_cover(sees, need, time_limit=self.time_limit)
        if self.order == "gain":
            return self._greedy_unless_it_costs_a_view(context, sees, need)
        return self._first_of_shortest_tour(context.current, context.candidates, sees, need)

    def _first_of_shortest_tour(self, current: np.ndarray, candidates: np.ndarray,
                                sees: np.ndarray, need: int) -> int:
        """The first view of the shortest tour from ``current`` through one of up to
        ``alternatives`` minimum covers (the solved one first; ties keep it)."""
        assert self.last is not None
        t0 = time.perf_counter()
        covers = [self.last.views]
        if self.alternatives > 1:
            covers += other_covers(sees, need, self.last.views, self.alternatives - 1,
                                   self.time_limit)
        union = sorted(set().union(*covers))
        costs = self.tour_costs(current, candidates[union])
        best: tuple[float, list[int], list[int]] | None = None
        for cover in covers:
            nodes = [0, *(union.index(j) + 1 for j in cover)]
            sub = costs[np.ix_(nodes, nodes)]
            order = tour_order(sub)
            length = tour_length(sub, order)
            if best is None or length < best[0] - 1e-9:
                best = (length, cover, order)
        assert best is not None
        _, cover, order = best
        self.last = CoverSolution(cover, self.last.optimal,
                                  self.last.seconds + time.perf_counter() - t0)
        return cover[order[0]]

    def _greedy_unless_it_costs_a_view(self, context: ChoiceContext, sees: np.ndarray,
                                       need: int) -> int:
        """The greedy counterpart's view when a minimum cover contains it, else the view of the
        minimum cover with the largest gain.

        Minimum covers are rarely unique, and the belief is uncertain: leaving the greedy view
        only when the belief shows that taking it costs a view keeps the cover planner from
        trading a robust choice for an arbitrary one among equally small covers.
        """
        assert self.last is not None
        greedy = self.fallback.choose(context)
        if greedy in self.last.views:
            return greedy
        with_greedy = solve_partial_cover(sees, need, required=[greedy],
                                          time_limit=self.time_limit)
        if len(with_greedy.views) <= len(self.last.views):
            self.last = with_greedy
            return greedy
        return self.last.views[int(np.argmax(context.gains[self.last.views]))]
