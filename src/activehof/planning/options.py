"""What a user may set on each planner: one frozen, validated options type per kind of planner.

Every :class:`~activehof.planning.registry.PlannerSpec` names its options by a default instance
(``spec.options``); :meth:`~activehof.planning.registry.PlannerSpec.with_options` gives the
spec with other options of the same type, which :func:`~activehof.planning.scene.plan` and
:func:`~activehof.planning.registry.make_planner` take in place of the name::

    spec = planner_spec("active-hof").with_options(ActiveHOFOptions(visibility="hpr"))
    record, planner = plan(scene, spec, EpisodeSettings(alpha=0.8), predictor)

The options nest where a planner combines them (a cover planner's options are an Active-HOF
planner's plus its :class:`CoverOptions`). Each field is a :func:`~activehof.configs.option`:
a ``Literal`` choice or a bounded number, checked on construction (an unknown string names the
field and the values allowed), with the help line the CLI shows. The CLI's flags of ``plan``
and ``replay`` are derived from these fields (``activehof.cli.episode_args``): the flat name
``cover_order`` (the field ``order`` of ``cover``) is ``--cover-order``. A new option is a
field here (or on a planner's own options type, registered with its spec); nothing else
changes. What tells registered planners apart (dynamic or static, the carving, the fitting) is
not an option: it is how the spec builds its planner (``registry.ActiveHOFRecipe``); how a
fitted planner fits is (:class:`FitOptions`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from activehof.configs import Bounds, check_config, option
from activehof.planning.belief import PointVisibility
from activehof.planning.cover import CoverOrder, check_cover_alternatives
from activehof.planning.info_gain import InfoGainMetric
from activehof.reconstruction.fitting import PRIOR_WEIGHTS, FitConfig, FitPrior, WarmCarry


@dataclass(frozen=True)
class PlannerOptions:
    """The base of every planner's options: validated on construction
    (:func:`~activehof.configs.check_config`)."""

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class NoOptions(PlannerOptions):
    """A planner with nothing to set (random, uniform: their seed is the episode's)."""


@dataclass(frozen=True)
class CoverageOptions(PlannerOptions):
    """The coverage planners (:class:`~activehof.planning.greedy.CoveragePlanner`): the
    oracle and set-cover on the true surface, and the base of the Active-HOF planners'."""

    resolution: int = option(24, "coverage voxels per edge", bounds=Bounds(low=1))
    """Coverage voxels per edge of the point set's bounding cube."""
    motion_weight: float = option(
        0.0, "trade coverage against motion: utility = gain / |X| - weight * the move's cost "
             "(radians of joint motion on a robot); 0 = coverage only. Needs a scene whose reach "
             "prices moves", bounds=Bounds(low=0), cli=False)
    """Trade coverage against motion (:class:`~activehof.planning.motion.MotionAwarePlanner`):
    utility = gain / |X| - weight * the move's cost; 0 = coverage only. Needs a scene whose
    reach prices moves (a robot cell: the CLI's ``plan`` has none, so no flag)."""


@dataclass(frozen=True)
class ActiveHOFOptions(CoverageOptions):
    """The Active-HOF planners (greedy, on the prediction, carved or fitted)."""

    visibility: PointVisibility = option(
        "fast", "point visibility of Active-HOF: fast z-buffer or Katz HPR (paper); "
                "active-hof-hull, active-hof-mesh and active-hof-depth (and their covers) "
                "ray-cast their mesh instead")
    """Point visibility: "fast" (batched z-buffer) or "hpr" (Katz et al., the paper). The
    planners on a mesh (carved or not) ray-cast it instead."""
    spread_weight: float = option(
        0.0, "Active-HOF planners: score each candidate by its new coverage (a share of the "
             "belief) plus this weight times its angle to the nearest view taken (over pi); "
             "0 = Algorithm 1 (the default but for active-hof-mesh's 0.15)", bounds=Bounds(low=0),
        metavar="W")
    """Hedge the belief's gains with the spread of the views (:class:`GreedyChoice`)."""
    carve_fraction: float = option(
        0.0, "the hull and depth planners (and their covers): carve a voxel when more than this "
             "share of the images that see it show it empty (0: any one; about 0.2 for real "
             "photographs, whose masks miss shadows); the other planners do not carve",
        bounds=Bounds(0, 1, high_open=True), metavar="F")
    """The carved planners (``active-hof-hull``, ``active-hof-depth`` and their covers): a
    voxel is carved when more than this share of the images that see it show it empty; 0 = any
    single image (exact masks); about 0.2 for real photographs (docs/captures.md)."""
    fit_reconstruction: bool | None = option(
        None, "Active-HOF planners: plan as they do, and make the final reconstruction one fit "
              "to the masks (and a depth planner's depth) of every image; default: on for the "
              "RGB-only planners, off for the depth planners (the fitted planners always fit: "
              "--fit-final-steps sets theirs)")
    """Plan on the belief as it is and make the reconstruction at the end one fit on every
    image (a :class:`~activehof.planning.fitted_belief.FittedPredictor` with no planning fit,
    ``FitConfig(steps=0)``: its ``final_steps``; a depth planner's fit also reads the depth).
    None (the default): on for the planners that read no depth (``active-hof``,
    ``active-hof-static``, ``active-hof-hull`` and the covers of the first and last), where it
    is better on the real scans, the temple and the procedural objects; off for
    ``active-hof-depth`` and its cover, whose depth-corrected reconstruction it improves on the
    real scans by less than it loses on the procedural objects (docs/planning.md, "The final
    reconstruction"). False: the network's prediction, as in the paper. The plans are the
    planner's own either way; the fitted planners (``active-hof-fit``, ``active-hof-hull-fit``)
    reconstruct by a fit anyway, their ``fit.final_steps`` (0: from the last planning fit) says
    how."""


@dataclass(frozen=True)
class CoverOptions(PlannerOptions):
    """How a cover planner visits its minimum cover (:mod:`activehof.planning.cover`)."""

    order: CoverOrder = option(
        "gain", "cover planners: visit the view of the cover with the largest new coverage "
                "(gain) or the first of a short tour from the camera (tour)",
        cli_choices=("gain", "tour"))
    """Which view of the cover comes next: "gain" (the largest new coverage), "tour" (the first
    of a short tour from the current camera, by the angles between views) or "arm-tour" (the
    same in joint space: needs a robot scene, so the CLI does not offer it)."""
    alternatives: int = option(
        1, "with --cover-order tour: compare N minimum covers by the length of their tour and "
           "visit the shortest (1)", bounds=Bounds(low=1), metavar="N")
    """With a tour order: minimum covers compared by the length of their tour (the shortest is
    visited); 1 = the first one solved."""
    time_limit: float = option(1.0, "seconds per cover solve", bounds=Bounds(0, low_open=True),
                               cli=False)
    """Seconds per cover solve (then the best cover found so far, or the greedy one)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_cover_alternatives(self.order, self.alternatives)


@dataclass(frozen=True)
class ActiveHOFCoverOptions(ActiveHOFOptions):
    """The Active-HOF cover planners: an Active-HOF planner's options and how it visits its
    cover (flat names ``cover_order``, ``cover_alternatives``, ``cover_time_limit``)."""

    cover: CoverOptions = CoverOptions()


_FIT = FitConfig()


@dataclass(frozen=True)
class FitOptions(PlannerOptions):
    """What a user may set of the fitted planners' test-time fit (the rest of
    :class:`~activehof.reconstruction.fitting.FitConfig` stays at its default; flat names
    ``fit_prior``, ``fit_prior_scale``, ``fit_carry``, ``fit_steps``, ``fit_warm_steps``,
    ``fit_final_steps``)."""

    prior: FitPrior = option(
        _FIT.prior, "fitted planners: what the fit's prior holds near the network's output, the "
                    "points (default) or the output layer's parameters (the first default)")
    """:attr:`FitConfig.prior`."""
    prior_scale: float = option(
        1.0, "fitted planners: the prior's weight as a multiple of its own default (0.01 on the "
             "points, 0.5 on the parameters); smaller lets the masks move the shape further",
        bounds=Bounds(low=0), metavar="S")
    """The prior's weight over its default, ``FitConfig.prior_weight = S *
    fitting.PRIOR_WEIGHTS[prior]`` (so a change of prior keeps a sensible weight)."""
    carry: WarmCarry = option(
        _FIT.warm_carry, "fitted planners: what each later fit starts from, the last fit's "
                         "offset (default) or its moves of the points")
    """:attr:`FitConfig.warm_carry`."""
    steps: int = option(_FIT.steps, "fitted planners: Adam steps of the first fit",
                        bounds=Bounds(low=0), metavar="N")
    """:attr:`FitConfig.steps` (0: no planning fit; the final reconstruction still fits,
    :attr:`final_steps`)."""
    warm_steps: int = option(_FIT.warm_steps or 0,
                             "fitted planners: Adam steps of each later fit, from the last one",
                             bounds=Bounds(low=0), metavar="N")
    """:attr:`FitConfig.warm_steps`."""
    final_steps: int = option(_FIT.final_steps or 0,
                              "fitted planners: Adam steps of the final reconstruction's fit on "
                              "every image (0: the last planning fit's prediction)",
                              bounds=Bounds(low=0), metavar="N")
    """:attr:`FitConfig.final_steps` (0: None, the last planning fit's prediction)."""

    def fit_config(self, base: FitConfig) -> FitConfig:
        """``base`` with these settings."""
        return dataclasses.replace(
            base, prior=self.prior, prior_weight=self.prior_scale * PRIOR_WEIGHTS[self.prior],
            warm_carry=self.carry, steps=self.steps, warm_steps=self.warm_steps,
            final_steps=self.final_steps or None)


@dataclass(frozen=True)
class ActiveHOFFitOptions(ActiveHOFOptions):
    """The fitted Active-HOF planners: an Active-HOF planner's options and its fit's."""

    fit: FitOptions = FitOptions()


@dataclass(frozen=True)
class InfoGainOptions(PlannerOptions):
    """The information-gain planner (:mod:`activehof.planning.info_gain`)."""

    metric: InfoGainMetric = option("rear-side-entropy",
                                    "information metric of the info-gain planner",
                                    name="ig_metric")
    """Its information metric (Isler et al. 2016's five; flat name ``ig_metric``)."""


@dataclass(frozen=True)
class PBNBVOptions(PlannerOptions):
    """PB-NBV (:mod:`activehof.planning.pb_nbv`): the paper's two parameters (its defaults)."""

    sectors: int = option(4, "PB-NBV's beta: longitude sectors of its global partition (the "
                             "next view comes from an unscanned sector beside a scanned one "
                             "until every sector is scanned; 1 = any view)",
                          bounds=Bounds(low=1))
    """beta (:mod:`activehof.planning.pb_nbv.partition`)."""
    max_clusters: int = option(10, "PB-NBV's T_max: the most Gaussian components per voxel "
                                   "kind (BIC chooses among 1..T_max)", bounds=Bounds(low=1))
    """T_max (:func:`activehof.planning.pb_nbv.planner.fit_ellipsoids`)."""
