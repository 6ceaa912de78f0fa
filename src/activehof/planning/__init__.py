"""View planning: Active-HOF (Algorithm 1), baselines, ground truth and the episode runner.

Every planner follows :class:`Planner` (reset / update / next_view / predicted_coverage) and
runs in :func:`run_episode` with any :class:`~activehof.capture.sensor.Sensor`. Planners are
built by name from :data:`REGISTRY`; the coverage planners are one
:class:`CoveragePlanner` on a shape belief (:mod:`activehof.planning.belief`) with a choice rule.
"""

from activehof.geometry.visibility import make_visibility
from activehof.planning.active_hof import ActiveHOFConfig, active_hof_planner
from activehof.planning.base import (
    CoverageGains,
    FixedCandidates,
    Planner,
    ResampledCandidates,
    ScoresCandidates,
    Snapshots,
    UnreachableCoverageError,
    candidate_count,
    first_view,
)
from activehof.planning.baselines import RandomPlanner, UniformSpreadPlanner
from activehof.planning.belief import (
    CarvedBelief,
    MeshBelief,
    PredictionBelief,
    Reconstructing,
    ShapeBelief,
    TrueSurfaceBelief,
)
from activehof.planning.choice import ChoiceContext, ChoiceRule, GreedyChoice
from activehof.planning.coverage import CoverageState
from activehof.planning.episode import (
    EpisodeRecord,
    EpisodeSettings,
    EpisodeStep,
    EpisodeViews,
    first_reach,
    run_episode,
)
from activehof.planning.greedy import CoveragePlanner, CoverageSettings
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.info_gain import METRICS, InfoGainPlanner, LogOddsConfig, LogOddsGrid
from activehof.planning.options import (
    ActiveHOFCoverOptions,
    ActiveHOFOptions,
    CoverageOptions,
    CoverOptions,
    InfoGainOptions,
    NoOptions,
    PlannerOptions,
)
from activehof.planning.registry import (
    REGISTRY,
    PlannerSpec,
    make_planner,
    planner_spec,
    register_planner,
)
from activehof.planning.set_cover import SetCoverChoice, min_partial_cover

__all__ = [
    "METRICS", "REGISTRY", "ActiveHOFConfig", "ActiveHOFCoverOptions", "ActiveHOFOptions",
    "CoverOptions", "CoverageOptions", "InfoGainOptions", "NoOptions", "PlannerOptions",
    "CarvedBelief", "ChoiceContext", "ChoiceRule",
    "CoverageGains", "CoveragePlanner", "CoverageSettings", "CoverageState", "EpisodeRecord",
    "EpisodeSettings", "EpisodeStep", "EpisodeViews", "FixedCandidates", "GreedyChoice",
    "GroundTruth",
    "InfoGainPlanner", "LogOddsConfig", "LogOddsGrid", "MeshBelief", "Planner", "PlannerSpec",
    "PredictionBelief", "RandomPlanner", "Reconstructing", "ResampledCandidates",
    "ScoresCandidates", "SetCoverChoice", "ShapeBelief", "Snapshots", "TrueSurfaceBelief",
    "UniformSpreadPlanner", "UnreachableCoverageError", "active_hof_planner", "candidate_count",
    "first_reach", "first_view", "make_planner", "make_visibility", "min_partial_cover",
    "planner_spec", "register_planner", "run_episode",
]
