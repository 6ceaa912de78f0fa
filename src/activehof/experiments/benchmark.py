"""``activehof benchmark``: every planner on one object suite under the field's measures.

Each unit is one registered planner on one object from one first view (seed), the episode unit
of every experiment (:func:`activehof.experiments.episodes.episode_unit`), run with the
simulated camera until the true coverage is complete or ``max_views`` views (the same first
view and candidate views for every planner). Its record gives the measures
(:mod:`activehof.planning.field_metrics`): PB-NBV's point coverage at 5 mm after 5, 10 and 20
views and its AUC over the view budget, the project's own surface coverage after 10 views and
views to 90 %, Chamfer-L1 and F-score of the final reconstruction (planners that make one),
planner time per view and camera path length. Point coverage is measured the same way for
every planner, on the true surface points its views see (what a dense depth camera would
measure); for planners that read depth it is also given on their back-projected depth points,
PB-NBV's own definition, which at our image sizes is limited by the pixel spacing.

Outputs in ``--out`` (:mod:`activehof.experiments.benchmark_report`): ``leaderboard.md``,
``.html``, ``.csv``, ``.json`` (each measure's mean and 95 % interval, the paired differences
against a reference planner), ``figures/coverage_curves.png`` (mean point coverage against
views with 95 % bands), and as every experiment ``results.csv`` / ``results.json`` /
``tables.md`` and the resumable unit cache ``units/``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from activehof.experiments.benchmark_suite import SuiteObject, get_suite, safe_id, suite_objects
from activehof.experiments.common import (
    Context,
    SweepSettings,
    error_of,
    failures_of,
    model_identity,
)
from activehof.experiments.episodes import EpisodeResult, episode_params, episode_unit
from activehof.experiments.runner import Unit
from activehof.planning.episode import first_reach
from activehof.planning.field_metrics import curve_auc, value_at
from activehof.planning.registry import planner_spec

NAME = "benchmark"
PLANNERS = ("pb-nbv", "active-hof-depth", "active-hof", "active-hof-hull", "info-gain",
            "oracle", "random", "uniform")
REFERENCE = "pb-nbv"
REVISIONS = {"pb-nbv": 2}
"""Revision of a planner's implementation, in its units' digest: bump it when a planner's choices
change so that cached units of it are recomputed (a digest holds the settings, not the code).
pb-nbv 2: the frontier test's 6-neighbourhood and the map's floor on the table plane."""


@dataclass(frozen=True)
class BenchmarkConfig(SweepSettings):
    """The benchmark's episodes: the shared sweep settings plus the planners and reference."""

    suite: str = "field"
    planners: tuple[str, ...] = PLANNERS
    reference: str = REFERENCE
    """The planner every other one is compared with, episode by episode."""
    budgets: tuple[int, ...] = (5, 10, 20)
    """View counts at which coverage is read."""
    seeds: int = 1
    size: int | None = 128

    def __post_init__(self) -> None:
        get_suite(self.suite)
        for name in (*self.planners, self.reference):
            planner_spec(name)  # a clear error names the registered planners
        if self.reference not in self.planners:
            raise ValueError(f"the reference planner {self.reference!r} must be one of the "
                             f"planners benchmarked ({', '.join(self.planners)})")
        if not self.budgets or min(self.budgets) < 1:
            raise ValueError(f"view budgets must be whole numbers >= 1, got {self.budgets}")
        if max(self.budgets) > self.max_views:
            # A budget past the last view would silently repeat the last view's coverage.
            raise ValueError(f"view budget {max(self.budgets)} exceeds max_views "
                             f"{self.max_views}: raise --max-views or drop the budget")


def default_config(quick: bool = False) -> BenchmarkConfig:
    if quick:
        return BenchmarkConfig(max_views=4, candidates=8, gt_points=1024, gt_reference=64,
                               size=64, budgets=(2, 4))
    return BenchmarkConfig()


def make_units(ctx: Context, cfg: BenchmarkConfig, objects: list[SuiteObject],
               sha: str | None) -> list[Unit]:
    """Units object x seed x planner; only what changes a result enters its digest."""
    config = cfg.planning()
    units = []
    for obj in objects:
        for seed in range(ctx.n_seeds(cfg.seeds)):
            for name in cfg.planners:
                spec = planner_spec(name)
                revision = f"revision {REVISIONS[spec.name]}" if spec.name in REVISIONS else ""
                units.append(Unit(
                    f"{safe_id(obj.source.object_id)}__{name}__s{seed}",
                    episode_params(ctx, obj.source, obj.group, name, seed, 1.0, "true", config,
                                   ctx.model, sha if spec.needs_predictor else None,
                                   label=revision)))
    keys = [u.key for u in units]
    if len(set(keys)) < len(keys):  # "a b" and "a_b" share a unit key, hence a cached result
        clash = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"two objects of the suite share the unit key {clash[0]!r}: rename one "
                         "of the meshes")
    return units


def observed_curve(planner: str, result: EpisodeResult, depth_cloud: bool = False
                   ) -> tuple[float, ...] | None:
    """A point-coverage curve of the episode: with the true surface points its views see as
    the observed points (every planner, the headline), or with ``depth_cloud`` PB-NBV's own,
    the back-projected depth points (planners that read depth; None for the others)."""
    if depth_cloud and not planner_spec(planner).reads_depth:
        return None
    return result.point_coverage if depth_cloud else result.point_coverage_seen


def measure_names(cfg: BenchmarkConfig) -> dict[str, str]:
    """Every measure of an episode row: key -> its label in the leaderboard."""
    names = {f"cov@{k}": f"point cov. @{k} views" for k in cfg.budgets}
    names.update({f"dcov@{k}": f"depth-cloud cov. @{k}" for k in cfg.budgets})
    names.update({"auc": f"point cov. AUC (1-{cfg.max_views})",
                  "surface@10": "surface cov. @10",
                  "views_to_90": "views to 90 % surface (max + 1: never)",
                  "chamfer_l1_mm": "Chamfer-L1 (mm)", "fscore": "F-score @1 %",
                  "s_per_view": "s per view", "path_m": "path (m)"})
    return names


def episode_row(unit: Unit, result, cfg: BenchmarkConfig) -> dict:
    """The plain row of one episode: its identity and every measure (None where missing;
    ``result``: an :class:`EpisodeResult`, or the failure of its unit)."""
    p = unit.params
    row = {"object": p.source.object_id, "group": p.group, "planner": p.planner,
           "seed": p.seed, "views": None, "error": error_of(result)}
    r = result if isinstance(result, EpisodeResult) else EpisodeResult()
    curve = observed_curve(p.planner, r)
    recon = r.reconstruction or {}
    views = first_reach(r.coverage_true, 0.9)
    row["views"] = r.views
    row.update({f"cov@{k}": value_at(curve, k) for k in cfg.budgets})
    cloud = observed_curve(p.planner, r, depth_cloud=True)
    row.update({f"dcov@{k}": value_at(cloud, k) for k in cfg.budgets})
    row.update({
        "auc": curve_auc(curve, cfg.max_views),
        "surface@10": value_at(r.coverage_true, 10),
        # An episode that never reached 90 % counts as one view past the budget (a floor).
        "views_to_90": None if row["error"] else (views or cfg.max_views + 1),
        "chamfer_l1_mm": None if "chamfer_l1" not in recon else 1e3 * recon["chamfer_l1"],
        "fscore": recon.get("fscore"), "s_per_view": r.seconds_per_view,
        "path_m": r.path_length})
    return row


def run(ctx: Context, cfg: BenchmarkConfig | None = None) -> dict:
    """Run the benchmark of ``cfg`` (default: the full one) into ``ctx.out``."""
    from activehof.experiments.benchmark_report import write_leaderboard

    cfg = cfg or default_config(ctx.quick)
    suite = get_suite(cfg.suite)
    per_group = ctx.objects if ctx.objects is not None else (1 if ctx.quick else None)
    objects = suite_objects(suite, ctx.meshes, per_group)
    if not objects:
        raise ValueError(f"suite {suite.label} has no objects")
    needs_model = any(planner_spec(p).needs_predictor for p in cfg.planners)
    sha = model_identity(ctx.model) if needs_model else None
    units = make_units(ctx, cfg, objects, sha)
    # The episode unit every experiment shares: its record carries the field's measures.
    results = ctx.sweep(episode_unit, units, "benchmark")
    rows = [episode_row(u, r, cfg) for u, r in zip(units, results, strict=True)]
    settings = {**asdict(cfg), "suite_label": suite.label, "seeds": ctx.n_seeds(cfg.seeds)}
    return write_leaderboard(ctx, cfg, suite, objects, units, results, rows, settings,
                             failures_of(units, results))
