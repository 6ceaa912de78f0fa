"""Active-HOF (the paper's Algorithm 1): the coverage planner on a Multi-HOF prediction.

Each step: predict P with Multi-HOF from the images so far (dynamic) or from the first image
only (static); voxelize P (majority rule); X_V^{1:k} = voxels seen from every past view; score
each candidate V' by |X_V' ∩ (X − X_V^{1:k})| and take the best; stop when
|X_V^{1:k}| >= alpha |X|. :func:`active_hof_planner` assembles it from the parts of
:mod:`activehof.planning.greedy` and :mod:`activehof.planning.belief`; with ``depth_fusion`` the
prediction is corrected by the measured depth first (Active-HOF with depth).
"""

from __future__ import annotations

from dataclasses import dataclass

from activehof.configs import check_choices
from activehof.geometry.viewspace import ViewSpace
from activehof.planning.belief import (
    CarvedBelief,
    PointVisibility,
    PredictionBelief,
    PredictorLike,
    ShapeBelief,
)
from activehof.planning.choice import ChoiceRule, GreedyChoice
from activehof.planning.greedy import CoveragePlanner, CoverageSettings
from activehof.reconstruction.depth_fusion import DepthFusionConfig


@dataclass(frozen=True)
class ActiveHOFConfig:
    """Settings of Active-HOF."""

    dynamic: bool = True
    """Re-predict P from all images after every view (True) or keep the first prediction."""
    n_points: int = 4096
    """Points of P at every prediction: sampled from the predictor (with ``depth_fusion``:
    from the depth-corrected surface)."""
    resolution: int = 24
    """Voxels per edge of P's bounding cube."""
    visibility: PointVisibility = "fast"
    """Point-set visibility: "fast" (batched z-buffer) or "hpr" (Katz et al., the paper).
    With ``depth_fusion`` the visibility is exact ray casting against the corrected mesh."""
    reference_views: int = 64
    """X keeps only voxels seen from one of this many Fibonacci views of W (the paper's
    externally-visible assumption: "our algorithm can cover only the visible points"), so the
    coverage estimate can reach 1. 0 = X is every voxel of P, Algorithm 1 to the letter."""
    seed: int = 0
    """Seed of the predictor's point samples (same seed = same P for the same images)."""
    tie_tolerance: float = 0.05
    """Past ``explore_after``, gains within this fraction of |X| of the best are ties, broken
    by spread over W (0 = exact ties only)."""
    explore_after: float = 1.0
    """Own coverage estimate from which near-ties count (the registry sets the target α)."""
    spread_weight: float = 0.0
    """Weigh each gain against the angle to the views taken (:class:`GreedyChoice`; 0 =
    Algorithm 1's gain alone)."""
    depth_fusion: DepthFusionConfig | None = None
    """Correct P with the measured depth of every image so far
    (:mod:`activehof.reconstruction.depth_fusion`), or with their masks alone
    (``DepthFusionConfig(carver=SilhouetteCarver())``, Active-HOF hull): a
    :class:`~activehof.planning.belief.CarvedBelief`; None = Algorithm 1, which plans on the
    prediction as it is."""

    def __post_init__(self) -> None:
        check_choices(self)


def active_hof_planner(predictor: PredictorLike, viewspace: ViewSpace,
                       config: ActiveHOFConfig | None = None, name: str = "active-hof",
                       choice: ChoiceRule | None = None) -> CoveragePlanner:
    """Algorithm 1 driven by a Multi-HOF predictor, as configured by ``config``.

    The belief is the prediction (dynamic or static, ``config.visibility``), or with
    ``config.depth_fusion`` that prediction corrected by the measured depth, seen by exact ray
    casting against the corrected mesh. ``name`` labels the planner in episode records.
    choice: the rule that picks the next view (default: Algorithm 1's greedy rule with the
    config's tie settings; the cover planners pass
    :class:`~activehof.planning.cover.ReplannedCoverChoice`).
    """
    config = config or ActiveHOFConfig()
    if config.n_points < 16:
        raise ValueError(f"n_points must be >= 16, got {config.n_points}")
    fusion = config.depth_fusion
    prediction = PredictionBelief(
        predictor, viewspace.object_origin, config.dynamic,
        config.n_points if fusion is None else fusion.predicted_points, config.seed,
        config.visibility)
    belief: ShapeBelief = prediction
    if fusion is not None:
        belief = CarvedBelief(prediction, fusion, config.n_points, config.seed)
    choice = choice or GreedyChoice(config.tie_tolerance, config.explore_after,
                                   config.spread_weight)
    return CoveragePlanner(name, belief, choice,
                           CoverageSettings(config.resolution, config.reference_views), viewspace)
