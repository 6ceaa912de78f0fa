"""The planning episode every experiment shares (coverage, multiview, novel-class, stopping).

One unit = one registered planner on one object from one first view, with the simulated camera
(:func:`activehof.planning.scene.plan`). Its params (:class:`EpisodeParams`) are the object
source, the planner, the seed, the level it runs to, the stopping rule, the episode settings
(:class:`~activehof.experiments.common.EpisodeConfig`), the model with its sha256 and, for a
fitted planner, its fit settings (:func:`planner_stamp`), so that the unit's digest changes
when its settings or inputs do (a change of a planner's code does not change it).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from dataclasses import dataclass, field

from activehof.data.sources import ObjectSource
from activehof.experiments.common import Context, EpisodeConfig, predictor
from activehof.experiments.records import IN_DIGEST_WHEN_SET
from activehof.experiments.runner import Unit, UnitFailure
from activehof.model.calibration import Evidence
from activehof.planning.episode import EpisodeSettings, StopRule, first_reach
from activehof.planning.registry import PlannerSpec, planner_spec
from activehof.reconstruction.fitting import FitConfig


@functools.lru_cache(maxsize=2)
def _scene(source: ObjectSource, size: int, gt_points: int, gt_reference: int,
           depth_noise: bool = False):
    """One PlanningScene per object and process (the ground truth is the expensive part)."""
    from activehof.capture.noise import DepthNoise
    from activehof.planning.scene import PlanningScene

    return PlanningScene.from_mesh(source.make_mesh(), size=size, gt_points=gt_points,
                                   gt_reference=gt_reference, seed=0,
                                   depth_noise=DepthNoise() if depth_noise else None)


@functools.lru_cache(maxsize=2)
def _calibration(path: str):
    """One calibration per file and process (experiment stopping passes its file)."""
    from activehof.model.calibration import CoverageCalibration

    return CoverageCalibration.load(path)


@dataclass(frozen=True)
class EpisodeParams:
    """The params of one episode unit (its digest and cache file are made of them)."""

    source: ObjectSource
    group: str
    """"dataset" or "mesh folder"."""
    planner: str
    seed: int
    alpha: float
    """The level the episode runs to."""
    stop: StopRule
    config: EpisodeConfig
    model: str
    model_sha256: str | None
    device: str
    label: str = ""
    """A name that only labels the unit (stopping: its role; novel-class: the training class
    of its model); it still enters the digest."""
    stamp: str = field(default="", metadata=IN_DIGEST_WHEN_SET)
    """What of the planner's behaviour its name does not say (:func:`planner_stamp`); in the
    digest only when set, so the units of every other planner keep the digests they had."""

    def settings(self) -> EpisodeSettings:
        cfg = self.config
        return EpisodeSettings(alpha=self.alpha, max_views=cfg.max_views, stop=self.stop,
                               seed=self.seed, candidates=cfg.candidates,
                               fixed_candidates=cfg.fixed_candidates)

    def spec(self) -> PlannerSpec:
        """The planner with the options of the config (the others' defaults; options written
        in the planner's name, ``pb-nbv@sectors=2``, override the config's)."""
        cfg = self.config
        return planner_spec(self.planner, resolution=cfg.resolution, ig_metric=cfg.ig_metric)


@dataclass(frozen=True)
class EpisodeResult:
    """What an episode unit keeps of its :class:`~activehof.planning.episode.EpisodeRecord`;
    an episode whose level its candidates cannot reach (set-cover) is ``unreachable``."""

    unreachable: bool = False
    reason: str | None = None
    """Why it is unreachable."""
    views: int | None = None
    stopped_by: str | None = None
    coverage_true: tuple[float, ...] | None = None
    coverage_pred: tuple[float, ...] | None = None
    seconds: float | None = None
    external_fraction: float | None = None
    views_left: tuple[int | None, ...] = ()
    coverage_estimate: tuple[float | None, ...] = ()
    coverage_bound: tuple[float, ...] | None = None
    evidence: tuple[Evidence | None, ...] = ()
    point_coverage: tuple[float, ...] | None = None
    """The field's measures (issue 28)."""
    point_coverage_seen: tuple[float, ...] | None = None
    reconstruction: dict[str, float] | None = None
    seconds_per_view: float | None = None
    path_length: float | None = None


def scene_for(params: EpisodeParams):
    cfg = params.config
    return _scene(params.source, cfg.size, cfg.gt_points, cfg.gt_reference, cfg.depth_noise)


def episode_unit(params: EpisodeParams) -> EpisodeResult:
    """One planner on one object from one first view (:class:`EpisodeParams`): it runs to its
    level ``alpha`` under its stopping rule ``stop``."""
    from activehof.planning.base import UnreachableCoverageError
    from activehof.planning.scene import plan

    p = params
    scene = scene_for(p)
    net = predictor(p.model, p.device) if planner_spec(p.planner).needs_predictor else None
    if net is not None and p.config.calibration_file:
        net.calibration = _calibration(p.config.calibration_file)
    try:
        record, _ = plan(scene, p.spec(), p.settings(), net)
    except UnreachableCoverageError as exc:
        return EpisodeResult(unreachable=True, reason=str(exc))
    return EpisodeResult(
        views=record.views, stopped_by=record.stopped_by,
        coverage_true=_floats(record.coverage_true), coverage_pred=_floats(record.coverage_pred),
        seconds=record.seconds, external_fraction=scene.ground_truth.external_fraction,
        views_left=tuple(step.views_left for step in record.steps),
        coverage_estimate=tuple(step.coverage_estimate for step in record.steps),
        coverage_bound=_floats(record.coverage_bound),
        evidence=tuple(step.evidence for step in record.steps),
        point_coverage=_floats(record.point_coverage),
        point_coverage_seen=_floats(record.point_coverage_seen),
        reconstruction=record.reconstruction, seconds_per_view=record.seconds_per_view,
        path_length=record.path_length)


def _floats(values) -> tuple[float, ...] | None:
    return None if values is None else tuple(float(v) for v in values)


def planner_stamp(spec: PlannerSpec) -> str:
    """What of a planner's behaviour its name does not say, for a unit's digest: a fitted
    planner's ``FitConfig`` with its options applied, every field of it (its defaults may
    change from one version to the next, and a cache must not hand back the episodes of the
    old ones; a new field reruns every fitted unit once), and so of a planner that fits its final
    reconstruction only (``fit_reconstruction``). Empty for every other planner."""
    fit_config = getattr(spec.build, "fit_config", None)
    fit = fit_config(spec.options) if fit_config is not None else None
    if not isinstance(fit, FitConfig):
        return ""
    # The weight as it acts: an unset one (its prior's default) and the same value set agree.
    plain = {**dataclasses.asdict(fit), "prior_weight": fit.weight_of_prior}
    text = json.dumps(plain, sort_keys=True)
    return f"fit {hashlib.sha256(text.encode()).hexdigest()[:12]}"


def episode_params(ctx: Context, source: ObjectSource, group: str, planner: str, seed: int,
                   alpha: float, stop: StopRule, config: EpisodeConfig, model: str,
                   sha: str | None, label: str = "") -> EpisodeParams:
    """The params of an episode unit (coverage, multiview, novel-class and stopping share it);
    label: a name that only labels it."""
    return EpisodeParams(source, group, planner, seed, alpha, stop, config, model, sha,
                         ctx.device, label, planner_stamp(planner_spec(planner)))


def levels_run(planner: str, alphas: tuple[float, ...]) -> tuple[float, ...]:
    """The levels a planner's episodes run to: one per level for planners whose choices depend
    on the target (set-cover solves once per level), else the highest only, read off at each."""
    return alphas if planner_spec(planner).alpha_dependent else (max(alphas),)


def measures_level(params: EpisodeParams, alpha: float) -> bool:
    """Whether the episode of ``params`` measures ``alpha``."""
    return not planner_spec(params.planner).alpha_dependent or abs(params.alpha - alpha) <= 1e-9


def views_to(unit: Unit[EpisodeParams], result: EpisodeResult | UnitFailure, alpha: float
             ) -> int | None:
    """Views this episode needed to reach ``alpha`` true coverage (None: not reached)."""
    if not isinstance(result, EpisodeResult) or result.unreachable:
        return None
    if not measures_level(unit.params, alpha):
        return None
    return first_reach(result.coverage_true, alpha)


def episodes(units: list[Unit[EpisodeParams]], results: list, alpha: float, planner: str,
             group: str | None = None) -> list[tuple[Unit[EpisodeParams], EpisodeResult]]:
    """The successful episodes of ``planner`` that measure level ``alpha`` (and ``group``)."""
    out = []
    for u, r in zip(units, results, strict=True):
        p = u.params
        if p.planner != planner or not isinstance(r, EpisodeResult):
            continue
        if not measures_level(p, alpha):
            continue
        if group is not None and p.group != group:
            continue
        out.append((u, r))
    return out
