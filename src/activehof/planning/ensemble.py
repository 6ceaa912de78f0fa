"""Planning on the disagreement of several predictions: the union of a prediction from every
image and predictions from subsets of them.

Algorithm 1 plans on one prediction and trusts it: where the network is wrong it calls a part
seen that the camera never saw. Predictions from subsets of the images disagree where the
images so far leave the shape open; the union of their points makes the belief reach into
those places, so that the greedy gain values views of them too. Members
(:data:`EnsembleMembers`):

* ``leave-one-out``: every image, and every image but one (k + 1 predictions after k images);
* ``singles``: every image, and each image alone.

After one image there is one member. ``EnsemblePredictor.sample`` gives the union (each member
an equal share of the points); the reconstruction at the end is the wrapped predictor's own.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from activehof.capture.sensor import Observation
from activehof.model.predictor import Predictor
from activehof.planning.belief import PredictorLike, ReconstructsAtTheEnd

EnsembleMembers = Literal["none", "leave-one-out", "singles"]


def member_views(kind: EnsembleMembers, k: int) -> list[list[int]]:
    """The view subsets of the members besides the prediction from every view, after k views
    (indices in the order taken); none after one view."""
    if kind == "none" or k < 2:
        return []
    if kind == "leave-one-out":
        return [[v for v in range(k) if v != left] for left in range(k)]
    return [[v] for v in range(k)]


class EnsemblePredictor:
    """``predictor``'s prediction from every view, joined by the network's predictions from the
    subsets of ``kind`` (``base``: the Multi-HOF predictor under ``predictor``, which predicts
    from subsets)."""

    def __init__(self, predictor: PredictorLike, base: Predictor, kind: EnsembleMembers):
        self.predictor, self.base, self.kind = predictor, base, kind

    @property
    def num_views(self) -> int:
        return self.predictor.num_views

    def reset(self, origin: np.ndarray | None = None) -> None:
        self.predictor.reset(origin=origin)

    def add(self, observation: Observation) -> None:
        self.predictor.add(observation)

    def sample(self, n: int, seed: int = 0) -> np.ndarray:
        """(n, 3) world points: the union of the members' predictions, n / members each."""
        subsets = member_views(self.kind, self.base.num_views)
        share = n // (len(subsets) + 1)
        if not subsets or share < 1:
            return self.predictor.sample(n, seed=seed)
        parts = [self.predictor.sample(n - share * len(subsets), seed=seed)]
        parts += [self.base.sample(share, seed=seed + 1 + i, views=views)
                  for i, views in enumerate(subsets)]
        return np.concatenate(parts)

    def reconstruct(self, n: int, seed: int = 0) -> np.ndarray:
        """The wrapped predictor's reconstruction from every image (not the union)."""
        if isinstance(self.predictor, ReconstructsAtTheEnd):
            return np.asarray(self.predictor.reconstruct(n, seed=seed))
        return self.predictor.sample(n, seed=seed)
