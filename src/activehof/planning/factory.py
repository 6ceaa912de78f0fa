"""Build any planner by name (the names of ``activehof plan --planner``)."""

from __future__ import annotations

from activehof.geometry.viewspace import ViewSpace
from activehof.planning.active_hof import ActiveHOFConfig, ActiveHOFPlanner, PredictorLike
from activehof.planning.base import Planner
from activehof.planning.baselines import RandomPlanner, UniformSpreadPlanner
from activehof.planning.depth_fusion import DepthFusionConfig
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.info_gain import InfoGainPlanner
from activehof.planning.oracle import OraclePlanner
from activehof.planning.set_cover import SetCoverPlanner

PLANNERS = ("active-hof", "active-hof-static", "active-hof-depth", "oracle", "set-cover",
            "info-gain", "random", "uniform")
NEEDS_PREDICTOR = ("active-hof", "active-hof-static", "active-hof-depth")
NEEDS_GROUND_TRUTH = ("oracle", "set-cover")


def make_planner(name: str, viewspace: ViewSpace, *, alpha: float = 0.9, seed: int = 0,
                 predictor: PredictorLike | None = None,
                 ground_truth: GroundTruth | None = None, visibility: str = "fast",
                 resolution: int = 24, ig_metric: str = "rear-side-entropy") -> Planner:
    """A planner called ``name`` (one of :data:`PLANNERS`).

    Active-HOF needs a ``predictor``; oracle and set-cover a ``ground_truth`` (they plan on the
    true surface). ``visibility`` applies to Active-HOF ("fast" or "hpr"); the ground-truth
    planners use exact ray casting. ``resolution`` is the coverage voxel grid's edge.
    """
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; choose one of {', '.join(PLANNERS)}")
    if name in NEEDS_PREDICTOR:
        if predictor is None:
            raise ValueError(f"planner {name!r} needs a predictor (activehof.model)")
        fusion = DepthFusionConfig() if name == "active-hof-depth" else None
        # The spread rule past the own estimate helps a prediction that misses the cavity; the
        # depth-corrected shape knows what is unexplained, and exact greedy did better with it
        # (docs/planning.md, "Active-HOF with depth").
        config = ActiveHOFConfig(dynamic=name != "active-hof-static", resolution=resolution,
                                 visibility=visibility, seed=seed, explore_after=alpha,
                                 tie_tolerance=(0.0 if fusion is not None
                                                else ActiveHOFConfig.tie_tolerance),
                                 depth_fusion=fusion)
        return ActiveHOFPlanner(predictor, viewspace, config)
    if name in NEEDS_GROUND_TRUTH:
        if ground_truth is None:
            raise ValueError(f"planner {name!r} plans on the true surface: give a ground_truth")
        if name == "oracle":
            return OraclePlanner(ground_truth, resolution)
        return SetCoverPlanner(ground_truth, alpha, resolution)
    if name == "info-gain":
        return InfoGainPlanner(viewspace, metric=ig_metric)
    if name == "random":
        return RandomPlanner(seed)
    return UniformSpreadPlanner(viewspace.center)
