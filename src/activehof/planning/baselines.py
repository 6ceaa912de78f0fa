"""Model-free baselines: random views and uniform spread (farthest point on W).

Neither looks at the images; both serve as floors for the planners that do.
"""

from __future__ import annotations

import numpy as np

from activehof.capture.sensor import Observation, require_object_in_view
from activehof.planning.base import check_candidates, least_crowded


class RandomPlanner:
    """A uniformly random candidate at every step (seeded: same seed, same choices)."""

    name = "random"

    def __init__(self, seed: int = 0):
        self.seed = int(seed)
        self._rng: np.random.Generator | None = None

    def reset(self, observation: Observation) -> None:
        require_object_in_view(observation)
        self._rng = np.random.default_rng(self.seed)

    def update(self, observation: Observation) -> None:
        require_object_in_view(observation)

    def next_view(self, candidates: np.ndarray) -> int:
        if self._rng is None:
            raise RuntimeError("random: call reset(first_observation) before next_view")
        return int(self._rng.integers(len(check_candidates(candidates))))

    def predicted_coverage(self) -> float | None:
        return None


class UniformSpreadPlanner:
    """The candidate farthest (in angle around W's centre) from every view taken so far.

    Farthest-point sampling on the view sphere: the views spread evenly over W.
    """

    name = "uniform"

    def __init__(self, center: np.ndarray | tuple[float, float, float]):
        self.center = np.asarray(center, dtype=np.float64).reshape(3)
        self.directions: list[np.ndarray] = []

    def _direction(self, pose: np.ndarray) -> np.ndarray:
        d: np.ndarray = np.asarray(pose)[..., :3, 3] - self.center
        unit: np.ndarray = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return unit

    def reset(self, observation: Observation) -> None:
        require_object_in_view(observation)
        self.directions = [self._direction(observation.camera_to_world)]

    def update(self, observation: Observation) -> None:
        require_object_in_view(observation)
        self.directions.append(self._direction(observation.camera_to_world))

    def next_view(self, candidates: np.ndarray) -> int:
        if not self.directions:
            raise RuntimeError("uniform: call reset(first_observation) before next_view")
        return least_crowded(self._direction(check_candidates(candidates)),
                             np.stack(self.directions))

    def predicted_coverage(self) -> float | None:
        return None
