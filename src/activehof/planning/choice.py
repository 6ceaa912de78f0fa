"""Choice rules of the coverage planner, and the one thing they are given: a ChoiceContext.

A coverage planner (:class:`~activehof.planning.greedy.CoveragePlanner`) scores every candidate
by the voxels of X it would newly cover; a :class:`ChoiceRule` then picks one. The rule sees
the planner's state only through a frozen :class:`ChoiceContext` built for that choice (the
candidates, the voxels each would see, X and X_V^{1:k}, the views taken), never the planner:
so a rule cannot depend on how the planner keeps its state, and a new rule is tested on a
context made by hand (``tests/test_architecture.py`` checks that no rule receives or imports
the planner).

Rules: :class:`GreedyChoice` (Algorithm 1: the largest gain, ties broken by spread) here,
:class:`~activehof.planning.set_cover.SetCoverChoice` (the exact minimum cover played back) and
:class:`~activehof.planning.cover.ReplannedCoverChoice` (the minimum cover re-solved each step).

Shapes: n candidates, k views taken, M occupied voxels of P.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from activehof.planning.base import least_crowded, nearest_taken_cosine
from activehof.planning.coverage import CoverageCounts


def _frozen(array: np.ndarray) -> np.ndarray:
    """A read-only copy: the context is a snapshot the rule may read, never write."""
    out = np.array(array, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class ChoiceContext(CoverageCounts):
    """What a choice rule may read of the planner's state at one choice (all arrays
    read-only copies, so the rule cannot change the planner and later steps cannot change
    the context). |X|, |X_V^{1:k}|, the own coverage estimate (``fraction``) and the open
    voxels are :class:`~activehof.planning.coverage.CoverageCounts`' of ``target`` and
    ``covered``."""

    candidates: np.ndarray
    """(n, 4, 4) camera_to_world of the candidates."""
    gains: np.ndarray
    """(n,) int: newly covered target voxels of each candidate, |X_V' ∩ (X − X_V^{1:k})|."""
    view_voxels: np.ndarray
    """(n, M) bool: the open voxels X − X_V^{1:k} each candidate sees (majority rule); False
    on the others (covered, or outside X), which no candidate can newly cover (and which are
    not computed)."""
    target: np.ndarray
    """(M,) bool: the voxels that count in X."""
    covered: np.ndarray
    """(M,) bool: X_V^{1:k}, the voxels the views taken cover."""
    taken: np.ndarray
    """(k, 4, 4) camera_to_world of the views taken, in order (k >= 1)."""
    taken_voxels: np.ndarray
    """(k, M) bool: the voxels each view taken sees, on the current P."""

    @classmethod
    def build(cls, candidates: np.ndarray, gains: np.ndarray, view_voxels: np.ndarray,
              target: np.ndarray, covered: np.ndarray, taken: np.ndarray,
              taken_voxels: np.ndarray) -> ChoiceContext:
        """A context of read-only copies of the given arrays (shapes as the fields)."""
        return cls(*(_frozen(a) for a in (candidates, gains, view_voxels, target, covered,
                                          taken, taken_voxels)))

    @property
    def current(self) -> np.ndarray:
        """(4, 4) the pose of the last view taken (where the camera is)."""
        pose: np.ndarray = self.taken[-1]
        return pose

    @property
    def taken_axes(self) -> np.ndarray:
        """(k, 3) optical axes (+z columns) of the views taken."""
        axes: np.ndarray = np.ascontiguousarray(self.taken[:, :3, 2])
        return axes


class ChoiceRule(Protocol):
    """Picks the next view of a coverage planner from a :class:`ChoiceContext`."""

    def reset(self) -> None:
        """Forget the last episode."""
        ...

    def choose(self, context: ChoiceContext) -> int:
        """Index into ``context.candidates`` of the next view."""
        ...


@dataclass(frozen=True)
class GreedyChoice:
    """argmax of the gain; ties go to the candidate farthest in angle from every view taken.

    Once the planner's own coverage estimate has reached ``explore_after`` (it believes it is
    done, yet the episode goes on: `--stop true`), gains within ``tie_tolerance`` x |X| of the
    best count as ties too. Algorithm 1 is unchanged up to its own stopping point; past it,
    chasing the last few predicted voxels re-picks near-duplicate views of an object whose
    prediction is wrong, while spreading keeps exploring W (measured: docs/planning.md).
    With a ``spread_weight`` the score is the gain as a share of |X| plus the weighted spread,
    at every step (``active-hof-mesh``); the tie rules then do not apply.
    """

    tie_tolerance: float = 0.0
    explore_after: float = 1.0
    spread_weight: float = 0.0
    """Score = gain / |X| + this x (the angle to the nearest view taken) / pi: a hedge against
    a wrong belief, which keeps the views apart while the gains are close (0: Algorithm 1)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.tie_tolerance < 1.0:
            raise ValueError(f"tie_tolerance is a fraction of |X| in [0, 1), got "
                             f"{self.tie_tolerance}")
        if self.spread_weight < 0:
            raise ValueError(f"spread_weight must be >= 0, got {self.spread_weight}")

    def reset(self) -> None:
        """Stateless."""

    def choose(self, context: ChoiceContext) -> int:
        gains = context.gains
        if self.spread_weight and len(context.taken):
            cosines = nearest_taken_cosine(context.candidates[:, :3, 2], context.taken_axes)
            spread = np.arccos(np.clip(cosines, -1.0, 1.0)) / np.pi
            gains = gains / max(context.num_target, 1) + self.spread_weight * spread
            return int(np.argmax(gains))
        tolerance = 0.0
        if self.tie_tolerance and context.fraction >= self.explore_after:
            tolerance = self.tie_tolerance * max(context.num_target, 1)
        tied = np.flatnonzero(gains >= gains.max() - tolerance)
        if len(tied) == 1 or not len(context.taken):
            return int(tied[0])
        # Every camera looks at W's centre, so the angle between optical axes (+z columns) is the
        # angle between the views' directions from the centre.
        return int(tied[least_crowded(context.candidates[tied, :3, 2], context.taken_axes)])
