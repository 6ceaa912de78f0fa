"""The oracle baseline: Active-HOF's greedy visibility maximisation on the true surface points.

The paper's first baseline of Experiment 2 ("Vis. max. (GT points)"): the same voxel coverage
and greedy choice as Active-HOF, but P is the object's externally visible surface points (from
:class:`~activehof.planning.ground_truth.GroundTruth`) instead of a prediction, and visibility is
exact ray casting on the true mesh by default.
"""

from __future__ import annotations

import numpy as np

from activehof.capture.sensor import Observation, require_object_in_view
from activehof.planning.active_hof import GreedyCoveragePlanner
from activehof.planning.coverage import make_visibility
from activehof.planning.ground_truth import GroundTruth


class OraclePlanner(GreedyCoveragePlanner):
    """Greedy coverage of the true externally visible surface points."""

    name = "oracle"

    def __init__(self, ground_truth: GroundTruth, resolution: int = 24,
                 visibility: str = "exact"):
        super().__init__(resolution)
        self.ground_truth = ground_truth
        self.visibility_method = visibility

    def reset(self, observation: Observation) -> None:
        require_object_in_view(observation)
        self._visibility = make_visibility(self.visibility_method, observation.intrinsics,
                                           raycaster=self.ground_truth.raycaster)
        self.poses = [np.asarray(observation.camera_to_world, dtype=np.float64)]
        self._set_points(self.ground_truth.points)

    def update(self, observation: Observation) -> None:
        require_object_in_view(observation)
        if self.state is None:
            raise RuntimeError("oracle: call reset(first_observation) before update")
        self._add_view(observation.camera_to_world)
