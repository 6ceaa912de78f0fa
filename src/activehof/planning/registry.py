"""Every planner by name: one table from a name to how it is built and what it needs.

The CLI's ``--planner`` choices and help, :func:`make_planner`, the experiments (labels, which
episodes need the model and its digest, which are solved per coverage level) and the docs'
planner table all read :data:`REGISTRY`. Adding a planner = a module that builds it + one
:class:`PlannerSpec` passed to :func:`register_planner`. Each spec names its options
(:mod:`activehof.planning.options`) by a default instance; the CLI's planner flags are derived
from the options types of the registered specs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

from activehof.configs import flat_options, flat_values, is_switch, with_flat_values
from activehof.geometry.viewspace import ViewSpace
from activehof.planning.active_hof import ActiveHOFConfig, active_hof_planner
from activehof.planning.base import Planner
from activehof.planning.baselines import RandomPlanner, UniformSpreadPlanner
from activehof.planning.belief import PredictorLike, TrueSurfaceBelief
from activehof.planning.choice import GreedyChoice
from activehof.planning.cover import ReplannedCoverChoice, TourCosts
from activehof.planning.episode import EpisodeSettings
from activehof.planning.fitted_belief import FittedPredictor
from activehof.planning.greedy import CoveragePlanner, CoverageSettings
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.info_gain import InfoGainPlanner
from activehof.planning.motion import PricesTours
from activehof.planning.options import (
    ActiveHOFCoverOptions,
    ActiveHOFFitOptions,
    ActiveHOFOptions,
    CoverageOptions,
    InfoGainOptions,
    NoOptions,
    PBNBVOptions,
    PlannerOptions,
)
from activehof.planning.pb_nbv import PBNBVConfig, PBNBVPlanner
from activehof.planning.set_cover import SetCoverChoice
from activehof.reconstruction.carving import DepthCarver
from activehof.reconstruction.depth_fusion import MESHED, SILHOUETTES, DepthFusionConfig
from activehof.reconstruction.fitting import FitConfig
from activehof.registries import Registry

_Options = TypeVar("_Options", bound=PlannerOptions)

MESH_SPREAD_WEIGHT = 0.15
"""``active-hof-mesh``'s spread weight (chosen among 0, 0.15 and 0.3 on real-dev and LIBERO's
objects, docs/planning.md)."""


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
    options: PlannerOptions = field(default_factory=NoOptions)
    """The planner's options (its spec's, or those given by :meth:`PlannerSpec.with_options`)."""

    def require_predictor(self) -> PredictorLike:
        if self.predictor is None:
            raise ValueError(f"planner {self.name!r} needs a predictor (activehof.model)")
        return self.predictor

    def require_ground_truth(self) -> GroundTruth:
        if self.ground_truth is None:
            raise ValueError(f"planner {self.name!r} plans on the true surface: give a "
                             "ground_truth")
        return self.ground_truth

    def options_as(self, kind: type[_Options]) -> _Options:
        """The options, which a builder expects of type ``kind`` (a TypeError names both)."""
        if not isinstance(self.options, kind):
            raise TypeError(f"planner {self.name!r} takes {kind.__name__}, got "
                            f"{type(self.options).__name__}")
        return self.options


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
    options: PlannerOptions = NoOptions()
    """Its options by default; their type is the planner's options type, whose fields the CLI
    offers as flags (:mod:`activehof.planning.options`)."""

    def with_options(self, options: PlannerOptions) -> PlannerSpec:
        """The same planner with other options, of the same type as :attr:`options` (a
        TypeError names the type it takes); pass it to ``plan`` or :func:`make_planner`."""
        if type(options) is not type(self.options):
            raise TypeError(f"planner {self.name!r} takes {type(self.options).__name__}, got "
                            f"{type(options).__name__}")
        return replace(self, options=options)

    def configured(self, **values: Any) -> PlannerSpec:
        """The same planner with the options named by flat name changed
        (``configured(resolution=32, cover_order="tour")``; the CLI's flags without ``--``).
        Names that only other registered planners have are ignored, so that one set of values
        serves several planners as the CLI's flags do; a name no planner has raises
        ValueError."""
        unknown = sorted(set(values) - {o.name for spec in (self, *REGISTRY.values())
                                        for o in flat_options(type(spec.options))})
        if unknown:
            raise ValueError(f"unknown planner option {', '.join(unknown)} (planner "
                             f"{self.name!r} takes {', '.join(flat_values(self.options))})")
        return replace(self, options=with_flat_values(self.options, values))

    def make(self, viewspace: ViewSpace, settings: EpisodeSettings,
             predictor: PredictorLike | None = None, ground_truth: GroundTruth | None = None,
             mover: PricesTours | None = None) -> Planner:
        """The planner, built with this spec's options."""
        return self.build(PlannerInputs(self.name, viewspace, settings, predictor, ground_truth,
                                        mover, self.options))


REGISTRY: Registry[PlannerSpec] = Registry("planner")


def register_planner(spec: PlannerSpec) -> PlannerSpec:
    """Add a planner to :data:`REGISTRY` (a name may be registered once)."""
    return REGISTRY.add(spec.name, spec)


def planner_spec(name: str, **defaults: Any) -> PlannerSpec:
    """The spec of a registered planner; a clear error lists the names there are.

    ``NAME@option=value@option=value`` is the planner with those of its options set, by flat
    name (the CLI's flags without ``--``): ``pb-nbv@sectors=2``,
    ``active-hof@visibility=hpr@resolution=32``. It is how the benchmark and
    ``benchmarks/planner_options.py`` compare settings of one planner side by side.
    ``defaults``: flat option values set first (the name's own override them). The label of
    such a spec names its settings, so that the tables tell the settings apart."""
    base, *settings = name.split("@")
    spec = REGISTRY.spec(base.strip())
    if defaults:
        spec = spec.configured(**defaults)
    if not settings:
        return spec
    values = _option_values(spec, settings)
    written = ", ".join(f"{key}={value}" for key, value in values.items())
    return replace(spec.configured(**values), label=f"{spec.label} ({written})")


def _option_values(spec: PlannerSpec, settings: list[str]) -> dict[str, Any]:
    """``["sectors=2", ...]`` as option values of ``spec``, each read as its option's type (its
    annotation, as the CLI's flags read them; choices and bounds are checked when the options
    are built)."""
    options = {o.name: o for o in flat_options(type(spec.options))}
    values: dict[str, Any] = {}
    for setting in settings:
        key, eq, text = (part.strip() for part in setting.partition("="))
        if not eq or key not in options:
            takes = ", ".join(options) or "no options"
            raise ValueError(f"cannot read {setting!r} of planner {spec.name!r}: write "
                             f"{spec.name}@OPTION=VALUE with one of its options ({takes})")
        kind = options[key].annotation
        try:
            values[key] = (text.lower() in ("1", "true", "yes") if is_switch(kind)
                           else kind(text) if kind in (int, float) else text)
        except ValueError:
            raise ValueError(f"planner {spec.name!r}: option {key} takes "
                             f"{'a whole number' if kind is int else 'a number'}, got "
                             f"{text!r}") from None
    return values


def make_planner(planner: str | PlannerSpec, viewspace: ViewSpace,
                 settings: EpisodeSettings | None = None, predictor: PredictorLike | None = None,
                 ground_truth: GroundTruth | None = None) -> Planner:
    """The planner called ``planner`` with its default options, or a spec (with other options:
    ``planner_spec(name).with_options(...)``), built for ``settings`` (its alpha and seed).
    Learned planners need a ``predictor``, ground-truth baselines a ``ground_truth``; a missing
    part raises ValueError naming it. (The "arm-tour" cover order also needs a robot to price
    moves: build it with :meth:`PlannerSpec.make`'s ``mover``, as
    :func:`activehof.planning.scene.plan` does in a robot scene.)"""
    spec = planner if isinstance(planner, PlannerSpec) else planner_spec(planner)
    return spec.make(viewspace, settings or EpisodeSettings(), predictor, ground_truth)


@dataclass(frozen=True)
class ActiveHOFRecipe:
    """How a registered Active-HOF planner is built: what tells the variants apart (fixed per
    name; what a user may set is in its :class:`~activehof.planning.options.ActiveHOFOptions`).
    Options with a ``cover`` (:class:`~activehof.planning.options.ActiveHOFCoverOptions`)
    make it the cover planner on the same belief."""

    dynamic: bool = True
    """Re-predict from every image (False: from the first only, ``active-hof-static``)."""
    carving: DepthFusionConfig | None = None
    """Carve the prediction by the images (depth, or silhouettes for the hull); None: plan on
    the prediction as it is."""
    tie_tolerance: float = ActiveHOFConfig.tie_tolerance
    """Near-ties past the own target, broken by spread (0: exact greedy)."""
    fit: FitConfig | None = None
    """Fit the prediction to the masks of every image (:mod:`planning.fitted_belief`)."""

    def fit_config(self, options: PlannerOptions) -> FitConfig | None:
        """The fit this recipe's planner makes with ``options`` (None: it does not fit; with
        ``fit_reconstruction`` an unfitted planner fits its final reconstruction only: by
        default where it reads no depth)."""
        if self.fit is None:
            reads_depth = self.carving is not None and isinstance(self.carving.carver,
                                                                   DepthCarver)
            asked = options.fit_reconstruction if isinstance(options, ActiveHOFOptions) else False
            at_the_end = not reads_depth if asked is None else asked
            return FitConfig(steps=0, use_depth=reads_depth) if at_the_end else None
        return options.fit.fit_config(self.fit) if isinstance(options, ActiveHOFFitOptions) \
            else self.fit

    def __call__(self, inputs: PlannerInputs) -> Planner:
        s, options = inputs.settings, inputs.options_as(ActiveHOFOptions)
        carved = (None if self.carving is None
                  else replace(self.carving, carve_fraction=options.carve_fraction))
        config = ActiveHOFConfig(dynamic=self.dynamic, resolution=options.resolution,
                                 visibility=options.visibility, seed=s.seed,
                                 explore_after=s.alpha, tie_tolerance=self.tie_tolerance,
                                 spread_weight=options.spread_weight,
                                 depth_fusion=carved)
        choice = None
        if isinstance(options, ActiveHOFCoverOptions):
            cover = options.cover
            # Past its own target the cover planner chooses as its greedy counterpart does.
            choice = ReplannedCoverChoice(s.alpha, cover.time_limit, cover.order,
                                          GreedyChoice(self.tie_tolerance, s.alpha),
                                          _arm_tour_costs(inputs, cover.order),
                                          cover.alternatives)
        predictor = inputs.require_predictor()
        fit = self.fit_config(options)
        if fit is not None:  # the prediction refined to the images (planning/fitted_belief):
            # after every image, or (steps 0) for the final reconstruction only
            predictor = FittedPredictor(predictor, fit)
        return active_hof_planner(predictor, inputs.viewspace, config, inputs.name, choice)


def _arm_tour_costs(inputs: PlannerInputs, order: str) -> TourCosts | None:
    """The joint-space tour costs of the "arm-tour" cover order (None for the other orders)."""
    if order != "arm-tour":
        return None
    mover = inputs.mover
    if mover is None:
        raise ValueError(f"planner {inputs.name!r} with cover order 'arm-tour' prices moves in "
                         "joint space: plan in a robot scene (its reach has tour_costs), or "
                         "use cover order 'tour'")
    return lambda _current, poses: mover.tour_costs(poses)


@dataclass(frozen=True)
class TrueSurfaceRecipe:
    """How the coverage planners on the true surface are built: greedy (the oracle) or the
    exact minimum cover played back (``set_cover``)."""

    set_cover: bool = False

    def __call__(self, inputs: PlannerInputs) -> Planner:
        options = inputs.options_as(CoverageOptions)
        return CoveragePlanner(inputs.name, TrueSurfaceBelief(inputs.require_ground_truth()),
                               SetCoverChoice(inputs.settings.alpha) if self.set_cover else None,
                               CoverageSettings(options.resolution))


COVER_CANDIDATES = 256
"""The cover planners solve over one fixed set this dense (issue 15: a cover is executed from
the views it was solved over, so the one set must offer what fresh samples would)."""

# The spread rule past the own estimate (tie tolerance 0.05) helps a prediction that misses the
# cavity; the depth-corrected shape knows what is unexplained, and exact greedy did better with
# it (docs/planning.md, "Active-HOF with depth").
register_planner(PlannerSpec(
    "active-hof", "Active-HOF (pred. points)",
    "Algorithm 1 on the prediction from the masked RGB images, re-predicted every view",
    ActiveHOFRecipe(), needs_predictor=True, cover_variant="active-hof-cover",
    options=ActiveHOFOptions()))
register_planner(PlannerSpec(
    "active-hof-static", "Active-HOF static",
    "Algorithm 1 on the prediction from the first image only",
    ActiveHOFRecipe(dynamic=False), needs_predictor=True, options=ActiveHOFOptions()))
register_planner(PlannerSpec(
    "active-hof-depth", "Active-HOF + depth",
    "Algorithm 1 on the prediction corrected by the measured depth",
    ActiveHOFRecipe(carving=DepthFusionConfig(), tie_tolerance=0.0), needs_predictor=True,
    reads_depth=True, cover_variant="active-hof-depth-cover", options=ActiveHOFOptions()))
register_planner(PlannerSpec(
    "active-hof-hull", "Active-HOF hull",
    "Algorithm 1 on the prediction carved by the silhouettes of the masked RGB images",
    ActiveHOFRecipe(carving=SILHOUETTES), needs_predictor=True,
    cover_variant="active-hof-hull-cover", options=ActiveHOFOptions()))
# The prediction as a closed mesh, ray-cast (no carving), with each gain hedged by the spread of
# the views: on real scans the z-buffer of the points misjudges what a view sees of a wrong
# prediction, and the spread keeps a belief that jitters from view to view from chasing its own
# noise (docs/planning.md, "Active-HOF on a mesh").
register_planner(PlannerSpec(
    "active-hof-mesh", "Active-HOF mesh",
    "Algorithm 1 on the prediction filled into a closed mesh and ray-cast, each gain weighed "
    "against the angle to the views taken",
    ActiveHOFRecipe(carving=MESHED), needs_predictor=True,
    options=ActiveHOFOptions(spread_weight=MESH_SPREAD_WEIGHT)))
register_planner(PlannerSpec(
    "active-hof-fit", "Active-HOF fitted",
    "Algorithm 1 on the prediction fitted to the masks of every image so far",
    ActiveHOFRecipe(fit=FitConfig()), needs_predictor=True, options=ActiveHOFFitOptions()))
register_planner(PlannerSpec(
    "active-hof-hull-fit", "Active-HOF hull fitted",
    "Algorithm 1 on the fitted prediction, carved by the silhouettes of the masked RGB images",
    ActiveHOFRecipe(carving=SILHOUETTES, fit=FitConfig()), needs_predictor=True,
    options=ActiveHOFFitOptions()))
register_planner(PlannerSpec(
    "active-hof-cover", "Active-HOF cover",
    "the minimum set cover of the rest of the prediction, re-solved every view",
    ActiveHOFRecipe(), needs_predictor=True, fixed_candidates=True, alpha_dependent=True,
    candidates=COVER_CANDIDATES, options=ActiveHOFCoverOptions()))
register_planner(PlannerSpec(
    "active-hof-depth-cover", "Active-HOF + depth cover",
    "the minimum set cover of the rest of the depth-corrected prediction, re-solved every view",
    ActiveHOFRecipe(carving=DepthFusionConfig(), tie_tolerance=0.0), needs_predictor=True,
    reads_depth=True, fixed_candidates=True, alpha_dependent=True, candidates=COVER_CANDIDATES,
    options=ActiveHOFCoverOptions()))
register_planner(PlannerSpec(
    "active-hof-hull-cover", "Active-HOF hull cover",
    "the minimum set cover of the rest of the silhouette-carved prediction, re-solved every view",
    ActiveHOFRecipe(carving=SILHOUETTES), needs_predictor=True, fixed_candidates=True,
    alpha_dependent=True, candidates=COVER_CANDIDATES, options=ActiveHOFCoverOptions()))
register_planner(PlannerSpec(
    "oracle", "Vis. max. (GT points)",
    "the same greedy coverage on the true surface, exact ray casting",
    TrueSurfaceRecipe(), needs_ground_truth=True, options=CoverageOptions()))
register_planner(PlannerSpec(
    "set-cover", "Set cover (optimal, GT)",
    "the exact minimum number of views on the true surface (integer program)",
    TrueSurfaceRecipe(set_cover=True), needs_ground_truth=True, fixed_candidates=True,
    alpha_dependent=True, options=CoverageOptions()))
register_planner(PlannerSpec(
    "info-gain", "Info. max. (depth)",
    "information gain on a log-odds voxel grid fed with the depth images",
    lambda inputs: InfoGainPlanner(inputs.viewspace,
                                   metric=inputs.options_as(InfoGainOptions).metric,
                                   name=inputs.name),
    reads_depth=True, options=InfoGainOptions()))
register_planner(PlannerSpec(
    "pb-nbv", "PB-NBV (depth)",
    "PB-NBV (RA-L 2025): voxel states, GMM ellipsoids projected into each view, beta sectors",
    lambda inputs: PBNBVPlanner(inputs.viewspace, PBNBVConfig(
        t_max=inputs.options_as(PBNBVOptions).max_clusters,
        beta=inputs.options_as(PBNBVOptions).sectors, seed=inputs.settings.seed)),
    reads_depth=True, options=PBNBVOptions()))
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
