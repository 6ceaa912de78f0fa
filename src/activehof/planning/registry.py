"""Every planner by name: one table from a name to how it is built and what it needs.

The CLI's ``--planner`` choices and help, :func:`make_planner`, the experiments (labels, which
episodes need the model and its digest, which are solved per coverage level) and the docs'
planner table all read :data:`REGISTRY`. Adding a planner = a module that builds it + one
:class:`PlannerSpec` passed to :func:`register_planner`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

from activehof.geometry.viewspace import ViewSpace
from activehof.planning.active_hof import ActiveHOFConfig, active_hof_planner
from activehof.planning.base import Planner
from activehof.planning.baselines import RandomPlanner, UniformSpreadPlanner
from activehof.planning.belief import PredictorLike, TrueSurfaceBelief
from activehof.planning.cover import ReplannedCoverChoice, TourCosts
from activehof.planning.episode import EpisodeSettings
from activehof.planning.fitted_belief import FittedPredictor
from activehof.planning.greedy import CoveragePlanner, CoverageSettings, GreedyChoice
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.info_gain import InfoGainPlanner
from activehof.planning.motion import PricesTours
from activehof.planning.pb_nbv import PBNBVConfig, PBNBVPlanner
from activehof.planning.set_cover import SetCoverChoice
from activehof.reconstruction.depth_fusion import SILHOUETTES, DepthFusionConfig
from activehof.reconstruction.fitting import FitConfig


@dataclass(frozen=True)
class PlannerInputs:
    """What a planner may be built from; each spec says which parts it needs."""

    name: str
    viewspace: ViewSpace
    settings: EpisodeSettings
    predictor: PredictorLike | None = None
    ground_truth: GroundTruth | None = None
    mover: PricesTours | None = None
    """What prices the moves of a tour (a robot), for the "arm-tour" cover order."""

    def require_predictor(self) -> PredictorLike:
        if self.predictor is None:
            raise ValueError(f"planner {self.name!r} needs a predictor (activehof.model)")
        return self.predictor

    def require_ground_truth(self) -> GroundTruth:
        if self.ground_truth is None:
            raise ValueError(f"planner {self.name!r} plans on the true surface: give a "
                             "ground_truth")
        return self.ground_truth


@dataclass(frozen=True)
class PlannerSpec:
    """One registered planner."""

    name: str
    """The name of ``activehof plan --planner`` and of episode records."""
    label: str
    """Its column label in the experiments' tables."""
    summary: str
    """One line for ``--help`` and the docs' planner table."""
    build: Callable[[PlannerInputs], Planner]
    needs_predictor: bool = False
    """Plans on a Multi-HOF prediction (the model enters the experiments' unit digests)."""
    needs_ground_truth: bool = False
    """Plans on the true surface (a baseline that no real robot can run)."""
    reads_depth: bool = False
    """Reads the depth images (besides the masked RGB)."""
    fixed_candidates: bool = False
    """Plans once over one fixed candidate set, so episodes must offer the same set each step."""
    alpha_dependent: bool = False
    """Its choices depend on the coverage target (experiments run one episode per level)."""
    candidates: int | None = None
    """Candidates per step when the episode's settings give no count (None: the ε-net's)."""
    cover_variant: str | None = None
    """The registered planner that plans the whole cover on the same belief (None: none)."""


REGISTRY: dict[str, PlannerSpec] = {}


def register_planner(spec: PlannerSpec) -> PlannerSpec:
    """Add a planner to :data:`REGISTRY` (a name may be registered once)."""
    if spec.name in REGISTRY:
        raise ValueError(f"a planner called {spec.name!r} is already registered")
    REGISTRY[spec.name] = spec
    return spec


def planner_spec(name: str) -> PlannerSpec:
    """The spec of a registered planner; a clear error lists the names there are."""
    if name not in REGISTRY:
        raise ValueError(f"unknown planner {name!r}; choose one of {', '.join(REGISTRY)}")
    return REGISTRY[name]


def make_planner(name: str, viewspace: ViewSpace, settings: EpisodeSettings | None = None,
                 predictor: PredictorLike | None = None,
                 ground_truth: GroundTruth | None = None) -> Planner:
    """The planner called ``name``, built for ``settings`` (its alpha, seed, visibility,
    resolution and info-gain metric). Learned planners need a ``predictor``, ground-truth
    baselines a ``ground_truth``; a missing part raises ValueError naming it. (The "arm-tour"
    cover order also needs a robot to price moves: build it with ``PlannerInputs(mover=...)``,
    as :func:`activehof.planning.scene.plan` does in a robot scene.)"""
    spec = planner_spec(name)
    return spec.build(PlannerInputs(name, viewspace, settings or EpisodeSettings(), predictor,
                                    ground_truth))


def _active_hof(dynamic: bool, fusion: DepthFusionConfig | None, tie_tolerance: float,
                cover: bool = False, fit: FitConfig | None = None
                ) -> Callable[[PlannerInputs], Planner]:
    def build(inputs: PlannerInputs) -> Planner:
        s = inputs.settings
        carved = None if fusion is None else replace(fusion, carve_fraction=s.carve_fraction)
        config = ActiveHOFConfig(dynamic=dynamic, resolution=s.resolution,
                                 visibility=s.visibility, seed=s.seed, explore_after=s.alpha,
                                 tie_tolerance=tie_tolerance, depth_fusion=carved)
        # Past its own target the cover planner chooses as its greedy counterpart does.
        choice = (ReplannedCoverChoice(s.alpha, s.cover_time_limit, s.cover_order,
                                       GreedyChoice(tie_tolerance, s.alpha),
                                       _arm_tour_costs(inputs), s.cover_alternatives)
                  if cover else None)
        predictor = inputs.require_predictor()
        if fit is not None:  # the prediction refined to the images (planning/fitted_belief)
            predictor = FittedPredictor(predictor, fit)
        return active_hof_planner(predictor, inputs.viewspace, config, inputs.name, choice)
    return build


def _arm_tour_costs(inputs: PlannerInputs) -> TourCosts | None:
    """The joint-space tour costs of the "arm-tour" cover order (None for the other orders)."""
    if inputs.settings.cover_order != "arm-tour":
        return None
    mover = inputs.mover
    if mover is None:
        raise ValueError(f"planner {inputs.name!r} with cover order 'arm-tour' prices moves in "
                         "joint space: plan in a robot scene (its reach has tour_costs), or "
                         "use cover order 'tour'")
    return lambda _current, poses: mover.tour_costs(poses)


def _on_true_surface(set_cover: bool) -> Callable[[PlannerInputs], Planner]:
    def build(inputs: PlannerInputs) -> Planner:
        s = inputs.settings
        return CoveragePlanner(inputs.name, TrueSurfaceBelief(inputs.require_ground_truth()),
                               SetCoverChoice(s.alpha) if set_cover else None,
                               CoverageSettings(s.resolution))
    return build


COVER_CANDIDATES = 256
"""The cover planners solve over one fixed set this dense (issue 15: a cover is executed from
the views it was solved over, so the one set must offer what fresh samples would)."""

# The spread rule past the own estimate (tie tolerance 0.05) helps a prediction that misses the
# cavity; the depth-corrected shape knows what is unexplained, and exact greedy did better with
# it (docs/planning.md, "Active-HOF with depth").
register_planner(PlannerSpec(
    "active-hof", "Active-HOF (pred. points)",
    "Algorithm 1 on the prediction from the masked RGB images, re-predicted every view",
    _active_hof(True, None, ActiveHOFConfig.tie_tolerance), needs_predictor=True,
    cover_variant="active-hof-cover"))
register_planner(PlannerSpec(
    "active-hof-static", "Active-HOF static",
    "Algorithm 1 on the prediction from the first image only",
    _active_hof(False, None, ActiveHOFConfig.tie_tolerance), needs_predictor=True))
register_planner(PlannerSpec(
    "active-hof-depth", "Active-HOF + depth",
    "Algorithm 1 on the prediction corrected by the measured depth",
    _active_hof(True, DepthFusionConfig(), 0.0), needs_predictor=True, reads_depth=True,
    cover_variant="active-hof-depth-cover"))
register_planner(PlannerSpec(
    "active-hof-hull", "Active-HOF hull",
    "Algorithm 1 on the prediction carved by the silhouettes of the masked RGB images",
    _active_hof(True, SILHOUETTES, ActiveHOFConfig.tie_tolerance), needs_predictor=True,
    cover_variant="active-hof-hull-cover"))
register_planner(PlannerSpec(
    "active-hof-fit", "Active-HOF fitted",
    "Algorithm 1 on the prediction fitted to the masks of every image so far",
    _active_hof(True, None, ActiveHOFConfig.tie_tolerance, fit=FitConfig()),
    needs_predictor=True))
register_planner(PlannerSpec(
    "active-hof-hull-fit", "Active-HOF hull fitted",
    "Algorithm 1 on the fitted prediction, carved by the silhouettes of the masked RGB images",
    _active_hof(True, SILHOUETTES, ActiveHOFConfig.tie_tolerance, fit=FitConfig()),
    needs_predictor=True))
register_planner(PlannerSpec(
    "active-hof-cover", "Active-HOF cover",
    "the minimum set cover of the rest of the prediction, re-solved every view",
    _active_hof(True, None, ActiveHOFConfig.tie_tolerance, cover=True), needs_predictor=True,
    fixed_candidates=True,
    alpha_dependent=True, candidates=COVER_CANDIDATES))
register_planner(PlannerSpec(
    "active-hof-depth-cover", "Active-HOF + depth cover",
    "the minimum set cover of the rest of the depth-corrected prediction, re-solved every view",
    _active_hof(True, DepthFusionConfig(), 0.0, cover=True), needs_predictor=True,
    reads_depth=True, fixed_candidates=True, alpha_dependent=True, candidates=COVER_CANDIDATES))
register_planner(PlannerSpec(
    "active-hof-hull-cover", "Active-HOF hull cover",
    "the minimum set cover of the rest of the silhouette-carved prediction, re-solved every view",
    _active_hof(True, SILHOUETTES, ActiveHOFConfig.tie_tolerance, cover=True),
    needs_predictor=True, fixed_candidates=True, alpha_dependent=True,
    candidates=COVER_CANDIDATES))
register_planner(PlannerSpec(
    "oracle", "Vis. max. (GT points)",
    "the same greedy coverage on the true surface, exact ray casting",
    _on_true_surface(False), needs_ground_truth=True))
register_planner(PlannerSpec(
    "set-cover", "Set cover (optimal, GT)",
    "the exact minimum number of views on the true surface (integer program)",
    _on_true_surface(True), needs_ground_truth=True, fixed_candidates=True,
    alpha_dependent=True))
register_planner(PlannerSpec(
    "info-gain", "Info. max. (depth)",
    "information gain on a log-odds voxel grid fed with the depth images",
    lambda inputs: InfoGainPlanner(inputs.viewspace, metric=inputs.settings.ig_metric),
    reads_depth=True))
register_planner(PlannerSpec(
    "pb-nbv", "PB-NBV (depth)",
    "PB-NBV (RA-L 2025): voxel states, GMM ellipsoids projected into each view, beta sectors",
    lambda inputs: PBNBVPlanner(inputs.viewspace, PBNBVConfig(seed=inputs.settings.seed)),
    reads_depth=True))
register_planner(PlannerSpec(
    "random", "Random", "a uniformly random candidate each step",
    lambda inputs: RandomPlanner(inputs.settings.seed)))
register_planner(PlannerSpec(
    "uniform", "Uniform spread", "the candidate farthest from every view taken (spread over W)",
    lambda inputs: UniformSpreadPlanner(inputs.viewspace.center)))



def planner_table() -> str:
    """The registered planners as a Markdown table (docs/planning.md holds exactly this; a test
    keeps the two equal)."""
    def mark(flag: bool) -> str:
        return "yes" if flag else ""

    rows = ["| planner | what it does | model | true mesh | depth |", "|---|---|---|---|---|"]
    rows += [f"| `{s.name}` | {s.summary} | {mark(s.needs_predictor)} | "
             f"{mark(s.needs_ground_truth)} | {mark(s.reads_depth)} |" for s in REGISTRY.values()]
    return "\n".join(rows) + "\n"
