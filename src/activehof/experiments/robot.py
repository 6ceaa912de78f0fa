"""Experiment 5 (Table VIII): Active-HOF in the simulated Jaco2 cell, six shoe types.

Heel, sneaker and derby shoes from the dataset's train split and boot, runner and kid shoes
from its test split (a procedural shoe of that type, generated from a fixed seed, where the
dataset has none) are placed in front of the simulated Jaco2 (activehof.robot.RobotCell: IK,
reachability, RealSense-like depth noise, table-plane segmentation). For several object yaws
and first views, Active-HOF plans among the *reachable* candidates until its predicted coverage
reaches 80 % (the paper's rule) or 20 views. Beside the views: unreachable candidates, the
joint-space motion cost (L1, radians), the segmentation IoU against the rendered mask and the
true coverage at the stop.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass, replace

import numpy as np

from activehof.configs import Bounds, option
from activehof.data.sources import ObjectSource
from activehof.experiments.common import (
    COUNT,
    FRACTION,
    IMAGE_SIZE,
    Context,
    dataset_sources,
    error_of,
    failures_of,
    figure_path,
    last_value,
    mean_std,
    model_identity,
    predictor,
    pyplot,
    require_data,
    result_fields,
    save_figure,
    with_dataset_size,
    write_outputs,
)
from activehof.experiments.records import to_plain
from activehof.experiments.runner import Unit, succeeded
from activehof.experiments.tables import PAPER, Table, fmt
from activehof.planning.episode import StopRule
from activehof.planning.field_metrics import path_length
from activehof.planning.reachable import ReachableCandidates
from activehof.planning.registry import REGISTRY, planner_spec

NAME = "robot"
SHOE_TYPES = {"heel": "train", "sneaker": "train", "derby": "train", "boot": "test",
              "runner": "test", "kid": "test"}
"""The paper's six shoes and the split each came from."""
GENERATED_SEED = 1000
"""Seed of the procedural shoe of a type the dataset's split lacks."""
MOTION_WEIGHT = 0.02
"""The motion-aware wrapper's weight in the motion comparison when --motion-weight gives none
(docs/robot.md)."""


@dataclass(frozen=True)
class RobotConfig:
    alpha: float = option(0.8, "predicted coverage to reach", bounds=FRACTION)
    """Predicted coverage to reach (the paper's 80 % of the reconstruction)."""
    yaws_deg: tuple[float, ...] = option((0.0, 90.0, 180.0, 270.0),
                                         "object yaws in degrees, e.g. 0,90,180,270",
                                         name="yaws")
    """Object yaws on the table (relative to the robot base)."""
    seeds: int = 2
    """First views / candidate sets per yaw."""
    max_views: int = option(20, "hard limit of views per episode", bounds=COUNT)
    candidates: int | None = option(None, "candidate views per step before the reachability "
                                          "filter (None: the ε-net's, 60)", bounds=COUNT)
    """Candidate views per step before the reachability filter (None: ε-net count, 60)."""
    size: int | None = option(None, "image size in pixels (None: the dataset's)",
                              bounds=IMAGE_SIZE)
    noise: bool = option(True, "exact depth instead of RealSense-like noise")
    """RealSense-like depth noise (segmentation works on noisy depth)."""
    gt_points: int = 4096
    gt_reference: int = 256
    resolution: int = 24
    motion_weight: float = option(
        0.0, "trade coverage against arm motion: utility = gain/|X| - w * cost (rad); 0 = off",
        bounds=Bounds(0.0))
    """Utility = gain / |X| - motion_weight * joint-path cost (radians); 0 = coverage only."""
    stop: StopRule = option("calibrated", "calibrated (the model's calibrated bound on the "
                                          "true coverage) or own (the paper's rule: the own "
                                          "estimate)",
                            cli_choices=("calibrated", "own"))
    """"calibrated": the model's calibrated lower bound on the true coverage reaches alpha
    (docs/planning.md); "own": the planner's own estimate does (the paper's rule)."""
    planner: str = option("active-hof", "a planner that sees only the images: active-hof, "
                                        "active-hof-depth, info-gain, ...")
    """Any registered planner that a robot can run, i.e. one that does not plan on the true
    surface: "active-hof" (Algorithm 1), "active-hof-hull" (the prediction carved by the
    masks), "active-hof-depth" (the prediction corrected by the cell's noisy depth,
    docs/planning.md), "info-gain", ..."""
    cover_alternatives: tuple[int, ...] = option(
        (4,), "with --motion: the cover-plus-tour rows, each the shortest arm tour of this "
        "many minimum covers", bounds=Bounds(2))
    """With ``motion``: one cover-plus-tour variant per count, the shortest joint-space tour of
    that many minimum covers (``CoverOptions.alternatives``)."""
    motion: bool = option(False, "also compare the arm's path of greedy next-best-view, the "
                                 "motion-aware wrapper and the replanned cover in a short tour "
                                 "(Table VIII-b)")
    """Also compare the arm's path (Table VIII-b) on the same episodes: greedy next-best-view
    (``planner``), the motion-aware wrapper around it, and the replanned cover of its belief
    visited in a short tour (its registered ``cover_variant``): by the angles
    between views, by the arm's joint-space motion, and the shortest joint-space tour among
    several minimum covers (``cover_alternatives``)."""

    def __post_init__(self) -> None:
        if planner_spec(self.planner).needs_ground_truth:
            raise ValueError(f"planner {self.planner!r} plans on the true surface, which a robot "
                             "does not have; choose a planner that sees only the images")
        if any(count < 2 for count in self.cover_alternatives):
            raise ValueError(f"each cover-plus-tour variant compares >= 2 covers, got "
                             f"{self.cover_alternatives}")


def default_config(quick: bool) -> RobotConfig:
    if quick:
        return RobotConfig(yaws_deg=(30.0,), seeds=1, max_views=3, candidates=8, gt_points=512,
                           gt_reference=32)
    return RobotConfig()


@dataclass(frozen=True)
class Shoe:
    """One of the paper's six shoes: a dataset shoe of its type, or a generated one."""

    type: str
    split: str
    object_id: str
    source: ObjectSource | None
    """The dataset shoe's source; None: generated from ``generated_seed``."""
    generated_seed: int | None


def pick_shoes(dataset) -> list[Shoe]:
    """One shoe per type: the first dataset shoe of that type in its split, else generated."""
    found = {}
    for oid in dataset.object_ids(classes=("shoe",)):
        meta = dataset.meta(oid)
        kind = meta.get("labels", {}).get("type")
        if kind in SHOE_TYPES and SHOE_TYPES[kind] == meta["split"] and kind not in found:
            found[kind] = oid
    shoes = []
    for kind, split in SHOE_TYPES.items():
        if kind in found:
            src = next(s for s in dataset_sources(dataset, split, ("shoe",))
                       if s.object_id == found[kind])
            shoes.append(Shoe(kind, split, found[kind], src, None))
        else:
            shoes.append(Shoe(kind, split, f"{kind}-generated", None, GENERATED_SEED))
    return shoes


def shoe_mesh(shoe: Shoe):
    """The shoe's mesh: its dataset mesh, or the procedural shoe of its type."""
    if shoe.source is not None:
        return shoe.source.make_mesh()
    from activehof.objects.mesh import normalize_mesh
    from activehof.objects.procedural import generate

    return normalize_mesh(generate("shoe", shoe.generated_seed or GENERATED_SEED,
                                   type=shoe.type))


@dataclass(frozen=True)
class RobotEpisode:
    """The settings of :class:`RobotConfig` a robot episode reads (its digest is made of
    them, so more yaws, seeds or variants reuse every cached episode)."""

    alpha: float
    max_views: int
    stop: StopRule
    candidates: int | None
    size: int
    noise: bool
    gt_points: int
    gt_reference: int
    resolution: int

    @classmethod
    def of(cls, cfg: RobotConfig) -> RobotEpisode:
        if cfg.size is None:
            raise ValueError("experiment robot: the image size must be resolved first")
        return cls(cfg.alpha, cfg.max_views, cfg.stop, cfg.candidates, cfg.size, cfg.noise,
                   cfg.gt_points, cfg.gt_reference, cfg.resolution)


@dataclass(frozen=True)
class RobotRun:
    """The planner settings of one variant (Table VIII's planner, or one of VIII-b's)."""

    planner: str
    motion_weight: float = 0.0
    cover_order: str = "gain"
    cover_alternatives: int = 1
    """The cover-plus-tour variant: the shortest arm tour of this many minimum covers."""


@dataclass(frozen=True)
class RobotParams:
    """The params of one robot unit (its digest and cache file are made of them)."""

    shoe: Shoe
    yaw_deg: float
    seed: int
    config: RobotEpisode
    run: RobotRun
    model: str
    model_sha256: str | None
    device: str


@dataclass(frozen=True)
class RobotResult:
    """One robot episode: views, the cell's counters and the poses it drove to."""

    views: int
    stopped_by: str
    reached: bool
    """The planner's stopping rule fired (not the view cap)."""
    coverage_pred: tuple[float, ...]
    coverage_true: tuple[float, ...] | None
    unreachable: int
    """Candidates the arm could not reach, over the episode."""
    offered: int
    """Candidates offered before the reachability filter."""
    steps: int
    motion_cost: float
    """L1 joint rotation over the episode, radians."""
    step_costs: tuple[float, ...]
    seg_iou: tuple[float, ...]
    """Segmentation IoU of each view against the rendered mask."""
    joints: tuple[tuple[float, ...], ...]
    poses: tuple[tuple[tuple[float, ...], ...], ...]
    """(V, 4, 4) camera poses."""
    seconds: float
    surface: tuple[tuple[float, ...], ...]
    """400 surface points of the shoe (the figure)."""


def robot_unit(params: RobotParams) -> RobotResult:
    """One episode (:class:`RobotParams`): a shoe at one yaw, one first view / candidate seed."""
    from activehof.geometry.camera import Intrinsics
    from activehof.objects.mesh import sample_surface, viewspace_around
    from activehof.planning import EpisodeSettings, GroundTruth
    from activehof.planning.scene import PlanningScene, episode_views, plan
    from activehof.robot import CellConfig, RobotCell, RobotEpisodeLog
    from activehof.robot.cell import REALSENSE_NOISE

    p = params
    cfg, run, seed = p.config, p.run, p.seed
    spec = planner_spec(run.planner).configured(
        resolution=cfg.resolution, cover_order=run.cover_order,
        cover_alternatives=run.cover_alternatives, motion_weight=run.motion_weight)
    mesh = shoe_mesh(p.shoe)
    intr = Intrinsics.square(cfg.size)
    space = viewspace_around(mesh, intr)
    cell = RobotCell(mesh, CellConfig(object_yaw_deg=p.yaw_deg), intrinsics=intr,
                     depth_noise=REALSENSE_NOISE if cfg.noise else None, seed=seed)
    truth = GroundTruth(mesh, space, intr, cfg.gt_points, cfg.gt_reference, 0)
    scene = PlanningScene(mesh, intr, space, cell, truth)  # the cell is the sensor and the reach
    settings = EpisodeSettings(alpha=cfg.alpha, max_views=cfg.max_views, stop=cfg.stop,
                               seed=seed, candidates=cfg.candidates)
    views = episode_views(scene, spec, settings)
    assert isinstance(views.candidates, ReachableCandidates)  # the scene has a reach
    log = RobotEpisodeLog(cell, views.candidates)  # the robot's results, step by step
    net = predictor(p.model, p.device) if spec.needs_predictor else None
    record, _ = plan(scene, spec, settings, net, replace(views, observers=(log,)))
    return RobotResult(
        views=record.views, stopped_by=record.stopped_by,
        reached=record.stopped_by != "cap", coverage_pred=tuple(record.coverage_pred or ()),
        coverage_true=None if record.coverage_true is None else tuple(record.coverage_true),
        unreachable=log.unreachable, offered=log.offered, steps=log.steps,
        motion_cost=log.motion_cost(), step_costs=tuple(log.step_costs().tolist()),
        seg_iou=tuple(log.segmentation_ious), joints=to_nested(log.joints),
        poses=to_nested(record.poses), seconds=record.seconds,
        surface=to_nested(sample_surface(mesh, 400, seed=0)[0]))


def to_nested(array: np.ndarray):
    """An array as nested tuples of floats (a result field)."""
    return tuple(to_nested(a) for a in array) if array.ndim > 1 else tuple(
        float(v) for v in array)


def summarize(units: list[Unit[RobotParams]], results: list) -> dict:
    out = {}
    done = succeeded(units, results)
    for kind in SHOE_TYPES:
        pairs = [(u, r) for u, r in done if u.params.shoe.type == kind]
        rs = [r for _, r in pairs]
        # An episode capped before 80 % counts with its views (the cap), as in Table II.
        views = mean_std(r.views for r in rs)
        out[kind] = {
            "n": len(rs), "mean": views[0], "std": views[1],
            "reached": sum(r.reached for r in rs),
            "unreachable_per_step": mean_std(r.unreachable / max(1, r.steps) for r in rs)[0],
            "unreachable_fraction": mean_std(r.unreachable / max(1, r.offered) for r in rs)[0],
            "motion_cost": mean_std(r.motion_cost for r in rs)[0],
            "motion_cost_per_move": mean_std(r.motion_cost / max(1, r.views - 1)
                                             for r in rs)[0],
            "seg_iou": mean_std(v for r in rs for v in r.seg_iou)[0],
            "true_coverage": mean_std(r.coverage_true[-1] for r in rs if r.coverage_true)[0],
            "true_reached": sum(r.coverage_true[-1] >= u.params.config.alpha - 1e-12
                                for u, r in pairs if r.coverage_true)}
    return out


def make_table(summary: dict, shoes: list[Shoe], cfg: RobotConfig) -> Table:
    kinds = list(SHOE_TYPES)
    s = [summary[k] for k in kinds]

    def row(label: str, values) -> list[str]:
        return [label, *values]

    rows = [row("Mean (ours)", [fmt(x["mean"], 2) for x in s]),
            row("σ (ours)", [fmt(x["std"], 2) for x in s]),
            row("Mean (paper)", [fmt(PAPER["VIII"][k][0], 2) for k in kinds]),
            row("σ (paper)", [fmt(PAPER["VIII"][k][1], 2) for k in kinds]),
            row("reached 80 %", [f"{x['reached']}/{x['n']}" for x in s]),
            row("unreachable cand. / step", [fmt(x["unreachable_per_step"], 1) for x in s]),
            row("motion cost (rad, L1)", [fmt(x["motion_cost"], 2) for x in s]),
            row("segmentation IoU", [fmt(x["seg_iou"]) for x in s]),
            row("true cov. at stop", [fmt(x["true_coverage"]) for x in s]),
            row("stopped at true >= target", [f"{x['true_reached']}/{x['n']}" for x in s])]
    origin = ", ".join(f"{sh.type}: {sh.object_id}" for sh in shoes)
    return Table("VIII", "Views to cover 80 % of the reconstruction for each type of shoe "
                         "(first three: train split, last three: test split)",
                 ["", *[k.capitalize() for k in kinds]], rows,
                 [f"ours over {len(cfg.yaws_deg)} yaws x the first views per yaw, "
                  f"{cfg.max_views}-view cap; shoes: {origin}."])


def findings(summary: dict) -> list[str]:
    train = [summary[k]["mean"] for k, s in SHOE_TYPES.items() if s == "train"
             and summary[k]["mean"] is not None]
    test = [summary[k]["mean"] for k, s in SHOE_TYPES.items() if s == "test"
            and summary[k]["mean"] is not None]
    lines = []
    if train and test:
        lines.append(f"Mean views: train-split shoes {np.mean(train):.2f}, test-split shoes "
                     f"{np.mean(test):.2f} (paper: 4.74 and 5.07, 'comparable').")
    reached = sum(s["reached"] for s in summary.values())
    total = sum(s["n"] for s in summary.values())
    lines.append(f"{reached} of {total} episodes reached 80 % predicted coverage within the cap.")
    return lines


def draw_figure(ctx: Context, units: list[Unit[RobotParams]], results: list) -> list[str]:
    """The arm's camera poses around each shoe (first episode per type), world frame."""
    from activehof.robot import ArmModel, CellConfig

    plt = pyplot()
    fig = plt.figure(figsize=(13, 8))
    for i, kind in enumerate(SHOE_TYPES):
        ax = fig.add_subplot(2, 3, i + 1, projection="3d")
        ax.set_title(kind, fontsize=9)
        hit = next(((u, r) for u, r in succeeded(units, results)
                    if u.params.shoe.type == kind), None)
        if hit is None:
            ax.set_axis_off()
            continue
        u, r = hit
        cell = CellConfig(object_yaw_deg=u.params.yaw_deg)
        arm, base_to_world = ArmModel.jaco2(cell.hand_eye()), cell.base_to_world()
        surface = np.asarray(r.surface)
        ax.scatter(*surface.T, s=1, c="0.5")
        drawn = [surface, base_to_world[None, :3, 3]]
        for j, q in enumerate(r.joints):
            chain = arm.chain_points(np.asarray(q)) @ base_to_world[:3, :3].T + base_to_world[:3, 3]
            color = plt.cm.viridis(j / max(1, len(r.joints) - 1))
            ax.plot(*chain.T, color=color, lw=1, alpha=0.7)
            pose = base_to_world @ arm.fk(np.asarray(q))
            c, z = pose[:3, 3], pose[:3, 2]  # camera centre and optical axis
            ax.quiver(*c, *(0.12 * z), color=color)
            ax.text(*c, str(j + 1), fontsize=7)
            drawn.append(chain)
        ax.scatter(*base_to_world[:3, 3], marker="s", s=30, c="k")
        ax.set_box_aspect(np.ptp(np.concatenate(drawn), axis=0))  # metric: equal axis scales
        ax.tick_params(labelsize=6)
    fig.suptitle("Jaco2 camera poses (numbered in order) and arm chains; black square: base")
    save_figure(fig, figure_path(ctx, "robot_poses.png"))
    return ["robot_poses.png"]


def planner_runs(cfg: RobotConfig) -> dict[str, RobotRun]:
    """{label: the planner settings of a unit}: the configured planner (Table VIII) and, with
    ``cfg.motion``, the variants of the motion comparison (Table VIII-b)."""
    runs = {"configured": RobotRun(cfg.planner, cfg.motion_weight)}
    if not cfg.motion:
        return runs
    cover = planner_spec(cfg.planner).cover_variant
    if cover is None:
        with_cover = ", ".join(s.name for s in REGISTRY.values() if s.cover_variant)
        raise ValueError(f"the motion comparison needs a planner with a cover variant "
                         f"({with_cover}), got {cfg.planner!r}")
    runs["greedy next-best-view"] = replace(runs["configured"], motion_weight=0.0)
    runs["motion-aware greedy"] = replace(runs["configured"],
                                          motion_weight=cfg.motion_weight or MOTION_WEIGHT)
    runs["cover, short tour"] = RobotRun(cover, cover_order="tour")
    runs["cover, arm tour"] = RobotRun(cover, cover_order="arm-tour")
    for count in cfg.cover_alternatives:
        runs[f"cover, shortest arm tour of {count} covers"] = RobotRun(
            cover, cover_order="arm-tour", cover_alternatives=count)
    return runs


def _run_tag(run: RobotRun) -> str:
    tag = run.planner
    if run.motion_weight:
        tag += f"+w{run.motion_weight:g}"
    if run.cover_order != "gain":
        tag += f"+{run.cover_order}"
    return tag + (f"x{run.cover_alternatives}" if run.cover_alternatives > 1 else "")


def motion_table(units: list[Unit[RobotParams]], results: list, runs: dict[str, RobotRun]
                 ) -> Table:
    """Table VIII-b: views and arm path of each variant over the same episodes."""
    rows = []
    for label, run in runs.items():
        if label == "configured":
            continue
        rs = [r for u, r in succeeded(units, results) if u.params.run == run]
        if not rs:
            continue
        rows.append([label, _run_tag(run), str(len(rs)),
                     fmt(mean_std(r.views for r in rs)[0], 2),
                     fmt(mean_std(r.motion_cost for r in rs)[0], 2),
                     fmt(mean_std(path_length(np.asarray(r.poses)) for r in rs)[0], 2),
                     f"{sum(r.reached for r in rs)}/{len(rs)}",
                     fmt(mean_std(r.coverage_true[-1] for r in rs if r.coverage_true)[0])])
    return Table("VIII-b", "Arm motion of greedy next-best-view, the motion-aware wrapper and the "
                 "replanned cover visited in a short tour: by view angles, by joint-space "
                 "motion, and the shortest joint-space tour of several minimum covers (same "
                 "shoes, yaws, first views)",
                 ["Variant", "Planner", "Episodes", "Views", "Arm path (rad, L1)",
                  "Camera travel (m)", "Reached target", "True cov. at stop"], rows,
                 ["all six shoes pooled; each episode runs until the planner's own estimate "
                  "reaches the target or the view cap."])


def stop_for_model(ctx: Context, cfg: RobotConfig) -> RobotConfig:
    """The config with the calibrated stop where the model calibrates the planner, else with
    the own-estimate rule (said on stderr): a model of one's own need not be calibrated."""
    from activehof.model.predictor import model_calibration
    from activehof.planning.scene import calibrated_or_own

    if cfg.stop != "calibrated" or calibrated_or_own(
            planner_spec(cfg.planner), model_calibration(ctx.model)) == "calibrated":
        return cfg
    print(f"experiment robot: the model has no calibration for {cfg.planner}; stopping on "
          "its own estimate (fit one with `activehof calibrate`)", file=sys.stderr)
    return replace(cfg, stop="own")


def run(ctx: Context, cfg: RobotConfig | None = None) -> dict:
    cfg = cfg or default_config(ctx.quick)
    dataset = require_data(ctx, "experiment robot")
    cfg = with_dataset_size(cfg, dataset)
    shoes = pick_shoes(dataset)
    cfg = stop_for_model(ctx, cfg)
    runs = planner_runs(cfg)
    sha = (model_identity(ctx.model)
           if any(planner_spec(r.planner).needs_predictor for r in runs.values()) else None)
    config = RobotEpisode.of(cfg)
    distinct = list({_run_tag(r): r for r in runs.values()}.values())
    units = [Unit(f"{sh.type}__{sh.object_id}__{_run_tag(run)}__y{int(yaw) % 360:03d}"
                  f"__s{seed}", RobotParams(sh, yaw, seed, config, run, ctx.model, sha,
                                             ctx.device))
             for run in distinct for sh in shoes for yaw in cfg.yaws_deg
             for seed in range(ctx.n_seeds(cfg.seeds))]
    results = ctx.sweep(robot_unit, units, "robot")
    rows = [result_row(u, r) for u, r in zip(units, results, strict=True)]
    main = [(u, r) for u, r in zip(units, results, strict=True)
            if u.params.run == runs["configured"]]
    main_units, main_results = [u for u, _ in main], [r for _, r in main]
    summary = summarize(main_units, main_results)
    tables = [make_table(summary, shoes, cfg)]
    if cfg.motion:
        tables.append(motion_table(units, results, runs))
    return write_outputs(ctx, NAME, {**asdict(cfg), "seeds": ctx.n_seeds(cfg.seeds),
                                     "shoes": to_plain(shoes)},
                         rows, summary, tables, findings(summary),
                         draw_figure(ctx, main_units, main_results),
                         failures_of(units, results))


def result_row(unit: Unit[RobotParams], result) -> dict:
    """The results.csv row of one robot unit (a failed one has its error and no figures)."""
    p = unit.params
    row = {"type": p.shoe.type, "object": p.shoe.object_id, "split": p.shoe.split,
           "planner": _run_tag(p.run), "yaw_deg": p.yaw_deg, "seed": p.seed}
    ok = result if isinstance(result, RobotResult) else None
    return {**row, **result_fields(result, ("views", "reached", "unreachable", "offered",
                                            "motion_cost")),
            "seg_iou": mean_std(ok.seg_iou if ok else [])[0],
            "coverage_true": last_value(ok.coverage_true if ok else None),
            "error": error_of(result)}
