"""View planning: Active-HOF (Algorithm 1), baselines, ground truth and the episode runner.

Every planner follows :class:`Planner` (reset / update / next_view / predicted_coverage) and
runs in :func:`run_episode` with any :class:`~activehof.capture.sensor.Sensor`.
"""

from activehof.planning.active_hof import ActiveHOFConfig, ActiveHOFPlanner
from activehof.planning.base import (
    FixedCandidates,
    Planner,
    ResampledCandidates,
    UnreachableCoverageError,
    candidate_count,
    first_view,
)
from activehof.planning.baselines import RandomPlanner, UniformSpreadPlanner
from activehof.planning.coverage import CoverageState, make_visibility
from activehof.planning.depth_fusion import DepthFusionConfig, fuse_depth, fuse_points
from activehof.planning.episode import EpisodeRecord, EpisodeStep, run_episode
from activehof.planning.factory import PLANNERS, make_planner
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.info_gain import METRICS, InfoGainPlanner, LogOddsConfig, LogOddsGrid
from activehof.planning.oracle import OraclePlanner
from activehof.planning.set_cover import SetCoverPlanner, min_partial_cover

__all__ = [
    "METRICS", "PLANNERS", "ActiveHOFConfig", "ActiveHOFPlanner", "CoverageState",
    "DepthFusionConfig", "EpisodeRecord", "EpisodeStep", "FixedCandidates", "GroundTruth",
    "InfoGainPlanner", "LogOddsConfig", "LogOddsGrid", "OraclePlanner", "Planner",
    "RandomPlanner", "ResampledCandidates", "SetCoverPlanner", "UniformSpreadPlanner",
    "UnreachableCoverageError", "candidate_count", "first_view", "fuse_depth", "fuse_points",
    "make_planner", "make_visibility", "min_partial_cover", "run_episode",
]
