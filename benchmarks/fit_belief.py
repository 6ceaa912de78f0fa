"""The fitted belief (planning/fitted_belief.py): what the test-time fit buys, and what it costs.

Five measurements, each printed as a table and, last, one JSON line:

* ``recon``: IoU and F-score@1 % at k views (default 4) on a dataset's test split (default
  ``data/real-dev``, the six real scans), for the prediction alone and carved by the masks
  (``hull``), without a fit and with each listed ``FitConfig``. The fit runs after every view,
  as it does while planning (so warm starts chain over the k views), and the points scored are
  the final reconstruction (one cold fit of ``FitConfig.final_steps`` steps on all k images,
  what ``plan`` and ``replay`` write; ``--points-of planning``: the last planning fit's);
* ``temple``: the same on fixed frames of an imported real capture (default ``runs/temple``:
  the frames ``active-hof`` chose in its replay), against the capture's visual hull;
* ``plan``: views to 70 / 80 / 90 % true coverage (``--stop true``, ``--seeds`` episodes per
  mesh from seed ``--seed`` on, default one, like Table II-b) of the oracle and the listed
  planners on every mesh of a folder, and their ratio to the oracle's views, over every
  episode and again over those where no planner hit the view cap short of 90 %;
* ``cost``: the planning step (update + next view, default candidates) of ``active-hof`` and
  of the fitted planners on one mesh, median over the steps of ``--episodes`` episodes (the
  planners taking turns), and the fit's share of it;
* ``demo``: views to 80 % (``--stop true``) on ``activehof demo``'s shoe;
* ``products``: the output-layer fit's two matrix products a step, (3 x hidden) x (hidden x
  points) and its gradient (3 x points) x (points x hidden), by torch in autograd's layout and
  in the fit's (the gradient made contiguous), and by numpy, one thread, and the layer's whole
  forward and backward pass both ways (MKL takes a slow path for a transposed thin gradient;
  docs/planning.md).

    OMP_WAIT_POLICY=PASSIVE python benchmarks/fit_belief.py recon --data data/real-dev
    OMP_WAIT_POLICY=PASSIVE python benchmarks/fit_belief.py temple --capture runs/temple
    OMP_WAIT_POLICY=PASSIVE python benchmarks/fit_belief.py plan --meshes ../shared/data/real-dev
    OMP_WAIT_POLICY=PASSIVE python benchmarks/fit_belief.py cost --cpu
    OMP_WAIT_POLICY=PASSIVE python benchmarks/fit_belief.py demo
    OMP_WAIT_POLICY=PASSIVE python benchmarks/fit_belief.py products

``--configs`` lists fit settings separated by ``;``: ``none`` (no fit), ``default`` (the shipped
:class:`~activehof.reconstruction.fitting.FitConfig`) or ``field=value,...`` changes of it
(``warm_steps=None,prior_weight=0.1``). ``plan``, ``cost`` and ``demo`` take one ``--fit``
setting for the ``-fit`` planners (default: theirs). The defaults of ``FitConfig`` were chosen
among a few settings on real-dev, the temple and the procedural test split at k = 4, so those
figures are in-sample for that choice; docs/planning.md ("The fitted belief") has them.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch starts its OpenMP pool

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from determinism import cpu_model  # noqa: E402  (benchmarks/determinism.py, beside this one)
from views_table import LEVELS, views_tables  # noqa: E402  (beside this one too)

from activehof.capture.sensor import Observation  # noqa: E402
from activehof.captures.replay import (  # noqa: E402
    CapturedViews,
    CapturedViewsSensor,
    replay_scene,
)
from activehof.cli.common import positive_int  # noqa: E402
from activehof.data.sources import mesh_folder_sources  # noqa: E402
from activehof.data.store import Dataset  # noqa: E402
from activehof.model.evaluate import (  # noqa: E402
    CORRECTIONS,
    reconstruct_object,
    reconstruction_metrics,
)
from activehof.model.predictor import Predictor, load_predictor  # noqa: E402
from activehof.objects.mesh import load_mesh, sample_surface  # noqa: E402
from activehof.planning.belief import PredictorLike  # noqa: E402
from activehof.planning.episode import EpisodeSettings  # noqa: E402
from activehof.planning.fitted_belief import FittedPredictor, OutputLayer  # noqa: E402
from activehof.planning.registry import planner_spec  # noqa: E402
from activehof.planning.scene import PlanningScene, episode_views, plan  # noqa: E402
from activehof.reconstruction.depth_fusion import fuse_points, predicted_draws  # noqa: E402
from activehof.reconstruction.fitting import FitConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared/data/real-dev"


def parse_config(spec: str) -> FitConfig | None:
    """``none`` -> None (no fit), ``default`` -> FitConfig(), ``a=1,b=x`` -> FitConfig with
    those fields (each value read as its default's type; ``None`` for an optional field)."""
    spec = spec.strip()
    if spec == "none":
        return None
    if spec in ("", "default"):
        return FitConfig()
    base = FitConfig()
    changes: dict[str, object] = {}
    for part in spec.split(","):
        name, eq, value = part.partition("=")
        name = name.strip()
        if not eq or name not in {f.name for f in dataclasses.fields(FitConfig)}:
            raise SystemExit(f"--configs/--fit: cannot read {part!r}; write FIELD=VALUE with a "
                             "FitConfig field")
        old = getattr(base, name)
        if value.strip() == "None":
            changes[name] = None
        elif isinstance(old, bool):
            changes[name] = value.strip().lower() in ("1", "true", "yes")
        elif isinstance(old, (int, float)) or old is None:
            changes[name] = (int(value) if isinstance(old, int) or old is None
                             else float(value))
        else:
            changes[name] = value.strip()
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


class EagerFit(FittedPredictor):
    """A fitted predictor that fits after every image, as the planners' beliefs do (they
    sample after each view), so the benchmark's warm starts chain like an episode's."""

    def add(self, observation: Observation) -> None:
        super().add(observation)
        if self.fits:
            self.fitted()


class FinalReconstruction(EagerFit):
    """Fits after every image like :class:`EagerFit` and samples the final reconstruction
    (:meth:`FittedPredictor.reconstruct`: what ``plan`` and ``replay`` write at the end)."""

    def sample(self, n: int, seed: int = 0) -> np.ndarray:
        return self.reconstruct(n, seed)


def fitted(base: Predictor, config: FitConfig | None, points: str = "final") -> PredictorLike:
    """The predictor of a fit setting, fitted after every image as the planners do, whose
    samples are the final reconstruction (``points="final"``) or the last planning fit's
    prediction (``"planning"``: what the planner plans on)."""
    if config is None:
        return base
    return FinalReconstruction(base, config) if points == "final" else EagerFit(base, config)


def fit_summary(predictor: PredictorLike, records_before: int = 0) -> dict:
    """Mean fit time (ms) and steps of the fits made (zeros without a fit)."""
    records = predictor.records[records_before:] if isinstance(predictor, FittedPredictor) \
        else []
    if not records:
        return {"fit_ms": 0.0, "fit_cpu_ms": 0.0, "fit_steps": 0.0}
    return {"fit_ms": round(1e3 * float(np.mean([r.seconds for r in records])), 1),
            "fit_cpu_ms": round(1e3 * float(np.mean([r.cpu_seconds for r in records])), 1),
            "fit_steps": round(float(np.mean([r.steps for r in records])), 1)}


def print_recon(rows: dict, k: int) -> None:
    print(f"| fit | correction | IoU k={k} | F-score@1% | fit ms / view (CPU) | steps / view |")
    print("|---|---|---|---|---|---|")
    for key, row in rows.items():
        config, correction = key.rsplit("/", 1)
        print(f"| {config} | {correction} | {row['iou']:.3f} | {row['fscore']:.3f} | "
              f"{row['fit_ms']:.0f} ({row['fit_cpu_ms']:.0f}) | {row['fit_steps']:.1f} |")


def recon(args: argparse.Namespace) -> dict:
    """IoU / F-score at k views, per fit setting and correction."""
    dataset = Dataset(args.data)
    base = load_predictor(args.model, device="cpu")
    rows = {}
    for spec in args.configs.split(";"):
        predictor = fitted(base, parse_config(spec), args.points_of)
        for correction in args.corrections.split(","):
            scores, t0 = [], time.perf_counter()
            for oid in dataset.object_ids(args.split)[::args.every]:
                preds, true, _ = reconstruct_object(predictor, dataset, oid,  # type: ignore[arg-type]
                                                    [args.k], correction=correction)
                scores.append(reconstruction_metrics(preds[args.k], true))
            rows[f"{spec}/{correction}"] = {
                "iou": float(np.mean([s["iou"] for s in scores])),
                "fscore": float(np.mean([s["fscore"] for s in scores])),
                "per_object_iou": [round(s["iou"], 3) for s in scores],
                **fit_summary(predictor), "seconds": round(time.perf_counter() - t0, 1)}
            print(spec, correction, rows[f"{spec}/{correction}"], flush=True)
    print_recon(rows, args.k)
    return {"recon": rows, "data": str(args.data), "k": args.k}


def temple_frames(args: argparse.Namespace, base: Predictor
                  ) -> tuple[PlanningScene, CapturedViewsSensor, list[int]]:
    """The capture's replay scene, its sensor and the frame indices to reconstruct from:
    ``--frames``, or those ``--frames-planner`` takes in its first ``--k`` views of a replay
    (seed ``--seed``)."""
    views = CapturedViews.load(args.capture)
    sensor = CapturedViewsSensor(views)
    scene = replay_scene(views, rendered_depth=False, seed=args.seed)
    if args.frames:
        return scene, sensor, [int(i) for i in args.frames.split(",")]
    settings = EpisodeSettings(alpha=0.9, max_views=args.k, stop="true", seed=args.seed)
    episode = episode_views(scene, planner_spec(args.frames_planner), settings,
                            views.camera_to_world)
    record, _ = plan(scene, args.frames_planner, settings, base, episode)
    return scene, sensor, [sensor.index_of(np.array(s.pose)) for s in record.steps]


def temple(args: argparse.Namespace) -> dict:
    """IoU / F-score against the visual hull from fixed real frames, per fit setting."""
    base = load_predictor(args.model, device="cpu")
    scene, sensor, frames = temple_frames(args, base)
    observations = [sensor.capture(sensor.views.camera_to_world[i]) for i in frames]
    reference = sample_surface(scene.mesh, 8192, seed=args.seed)[0]
    print(f"frames {frames}", flush=True)
    rows = {}
    n = args.points
    for spec in args.configs.split(";"):
        predictor = fitted(base, parse_config(spec), args.points_of)
        t0 = time.perf_counter()
        predictor.reset(origin=scene.viewspace.object_origin)
        for observation in observations:
            predictor.add(observation)
        for correction in args.corrections.split(","):
            fusion = CORRECTIONS[correction]
            if fusion is None:
                points = predictor.sample(n, seed=args.seed)
            else:
                points = fuse_points(predictor.sample(predicted_draws(n, fusion), seed=args.seed),
                                     observations, n, args.seed, fusion)
            metrics = reconstruction_metrics(points, reference)
            rows[f"{spec}/{correction}"] = {
                "iou": float(metrics["iou"]), "fscore": float(metrics["fscore"]),
                "chamfer_l1": float(metrics["chamfer_l1"]), **fit_summary(predictor),
                "seconds": round(time.perf_counter() - t0, 1)}
            print(spec, correction, rows[f"{spec}/{correction}"], flush=True)
    print_recon(rows, len(frames))
    return {"temple": rows, "capture": str(args.capture), "frames": frames}


def planner_with(name: str, base: Predictor, config: FitConfig | None
                 ) -> tuple[str, PredictorLike]:
    """The planner to run and its predictor: a ``-fit`` planner with another fit setting is
    its unfitted twin on a :class:`FittedPredictor` of that setting (what the registry builds)."""
    if config is None or not name.endswith("-fit"):
        return name, base
    return name.removesuffix("-fit"), FittedPredictor(base, config)


def fit_config(args: argparse.Namespace) -> FitConfig | None:
    return None if args.fit is None else parse_config(args.fit) or FitConfig(steps=0)


def plan_table(args: argparse.Namespace) -> dict:
    """Views to each level (stop true) per planner and mesh; means and ratios to the oracle."""
    predictor = load_predictor(args.model, device="cpu")
    config = fit_config(args)
    names = ["oracle", *args.planners.split(",")]
    views: dict[str, list[list[int]]] = {n: [] for n in names}
    seconds: dict[str, list[float]] = {n: [] for n in names}
    objects = meshes(Path(args.meshes))
    for seed in range(args.seed, args.seed + args.seeds):  # a first view per seed and mesh
        settings = EpisodeSettings(alpha=max(LEVELS), stop="true", seed=seed)
        for object_id, path in objects:
            scene = PlanningScene.from_mesh(load_mesh(path), args.size)
            for name in names:
                planner, given = planner_with(name, predictor, config)
                record, _ = plan(scene, planner, settings, None if name == "oracle" else given)
                views[name].append([record.views_to(a) or settings.max_views for a in LEVELS])
                seconds[name].append(record.seconds_per_view)
            print(seed, object_id, {n: views[n][-1] for n in names}, flush=True)

    ids = [object_id for _ in range(args.seeds) for object_id, _ in objects]
    out = views_tables(views, ids, settings.max_views, seconds)
    return {"plan": out, "meshes": str(args.meshes), "fit": args.fit,
            "seeds": list(range(args.seed, args.seed + args.seeds))}


def demo(args: argparse.Namespace) -> dict:
    """Views to ``--coverage`` (stop true) on ``activehof demo``'s shoe (procedural sneaker
    ``--seed``) of the oracle and the listed planners."""
    from activehof.objects.procedural import generate

    predictor = load_predictor(args.model, device="cpu")
    config = fit_config(args)
    scene = PlanningScene.from_mesh(generate("shoe", args.seed, type="sneaker"), seed=args.seed)
    settings = EpisodeSettings(alpha=args.coverage, stop="true", seed=args.seed)
    out = {}
    for name in ["oracle", *args.planners.split(",")]:
        planner, given = planner_with(name, predictor, config)
        record, _ = plan(scene, planner, settings, None if name == "oracle" else given)
        out[name] = {"views": record.views, "stopped_by": record.stopped_by}
        print(f"{name}: {record.views} views ({record.stopped_by})", flush=True)
    return {"demo": out, "coverage": args.coverage, "fit": args.fit}


def meshes(folder: Path) -> list[tuple[str, Path]]:
    """(id, mesh file) of every object of a mesh folder (real-dev's layout, or any other that
    ``activehof data build --meshes`` reads)."""
    return [(s.object_id, Path(str(s.path))) for s in mesh_folder_sources(folder)]


def cost(args: argparse.Namespace) -> dict:
    """Median planning step (ms) of each planner on one mesh, and the fit's part of it, over
    ``--episodes`` episodes (the planners take turns, so a machine whose speed drifts slows
    them alike), with each episode's own median beside it."""
    predictor = load_predictor(args.model, device="cpu")
    config = fit_config(args)
    scene = PlanningScene.from_mesh(load_mesh(args.mesh), args.size)
    settings = EpisodeSettings(alpha=0.99, stop="true", max_views=args.views, seed=args.seed)
    names = args.planners.split(",")
    runs: dict[str, list[dict]] = {name: [] for name in names}
    wall = time.perf_counter
    if args.cpu:  # every timer of the episode reads the process's CPU time (a loaded machine)
        time.perf_counter = time.process_time
    try:
        for _ in range(args.episodes):
            for name in names:
                runs[name].append(episode_cost(name, predictor, config, scene, settings))
    finally:
        time.perf_counter = wall
    out = {}
    for name, episodes in runs.items():
        steps = [s for e in episodes for s in e["steps"]]
        fits = [f for e in episodes for f in e["fits"]]
        out[name] = {"step_ms": round(float(np.median(steps)), 1),
                     "fit_ms": round(float(np.median(fits)), 1) if fits else 0.0,
                     "episode_step_ms": [round(float(np.median(e["steps"])), 1)
                                         for e in episodes],
                     "fit_steps": float(np.median([n for e in episodes for n in e["fit_steps"]]))
                     if fits else 0.0,
                     "views": episodes[0]["views"]}
        print(f"{name}: step {out[name]['step_ms']:.0f} ms (median of {len(steps)} over "
              f"{len(episodes)} episodes, each {out[name]['episode_step_ms']}), fit "
              f"{out[name]['fit_ms']:.0f} ms ({out[name]['fit_steps']:.0f} steps)", flush=True)
    return {"cost": out, "mesh": str(args.mesh), "threads": args.threads, "fit": args.fit,
            "clock": "process CPU" if args.cpu else "wall", "cpu": cpu_model()}


def episode_cost(name: str, predictor: Predictor, config: FitConfig | None,
                 scene: PlanningScene, settings: EpisodeSettings) -> dict:
    """One episode's planning steps and fits (ms), and the Adam steps of each fit."""
    planner_name, given = planner_with(name, predictor, config)
    record, planner = plan(scene, planner_name, settings, given)
    belief = getattr(planner, "belief", None)
    wrapped = getattr(getattr(belief, "prediction", belief), "predictor", None)
    fits = wrapped.records[1:] if isinstance(wrapped, FittedPredictor) else []
    return {"steps": [1e3 * s.seconds for s in record.steps[1:]],  # the first is not planned
            "fits": [1e3 * r.seconds for r in fits], "fit_steps": [r.steps for r in fits],
            "views": record.views}


def products(args: argparse.Namespace) -> dict:
    """ms per call of the output-layer fit's forward and gradient products at the fit's sizes
    (``FitConfig.points`` of 1024, hidden 1024): torch as autograd would compute them from
    ``(w.T @ features).T`` (the gradient a transposed view), torch with the gradient made
    contiguous first (:class:`~activehof.planning.fitted_belief.OutputLayer`, as the fit
    computes them), and numpy's BLAS, each on one thread; then a whole forward and backward
    pass of the layer both ways. The CPU and torch's BLAS are named."""
    from threadpoolctl import threadpool_limits  # type: ignore[import-untyped]

    torch.set_num_threads(1)
    n, hidden = FitConfig().points, 1024
    rng = np.random.default_rng(0)
    features = torch.as_tensor(rng.random((hidden, 4 * n), dtype=np.float32))  # (hidden, N)
    w, grad = torch.rand(hidden, 3), torch.rand(n, 3)
    chunk = features[:, n:2 * n]
    rows = np.ascontiguousarray(chunk.T.numpy())  # numpy's layout: (points, hidden)
    params = torch.rand(hidden, 3, requires_grad=True)
    bias = torch.rand(3, requires_grad=True)

    def ms(fn) -> float:
        fn()
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            fn()
        return round(1e3 * (time.perf_counter() - t0) / args.repeats, 3)

    def autograd_pass() -> None:
        ((params.T @ chunk).T + bias).backward(grad)

    def layer_pass() -> None:
        OutputLayer.apply(params, bias, chunk).backward(grad)

    with threadpool_limits(1):
        out = {"torch, autograd's layout": {
                   "forward": ms(lambda: w.T @ chunk), "gradient": ms(lambda: grad.T @ chunk.T),
                   "pass": ms(autograd_pass)},
               "torch, contiguous gradient (the fit's)": {
                   "forward": ms(lambda: w.T @ chunk),
                   "gradient": ms(lambda: grad.T.contiguous() @ chunk.T),
                   "pass": ms(layer_pass)},
               "numpy": {"forward": ms(lambda: rows @ w.numpy()),
                         "gradient": ms(lambda: rows.T @ grad.numpy()), "pass": None}}
    blas = "MKL" if "mkl" in torch.__config__.show().lower() else "other"
    print(f"CPU: {cpu_model()}; torch's BLAS: {blas}\n| products | forward (ms) | gradient (ms)"
          " | forward + backward of the layer (ms) |\n|---|---|---|---|")
    for name, row in out.items():
        whole = "—" if row["pass"] is None else f"{row['pass']:.3f}"
        print(f"| {name} | {row['forward']:.3f} | {row['gradient']:.3f} | {whole} |")
    return {"products": out, "cpu": cpu_model(), "torch_blas": blas}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("what", choices=("recon", "temple", "plan", "cost", "demo", "products"))
    parser.add_argument("--model", default="default")
    parser.add_argument("--data", default="data/real-dev", help="recon: dataset folder")
    parser.add_argument("--split", default="test")
    parser.add_argument("--k", type=int, default=4, help="recon / temple: views fed")
    parser.add_argument("--every", type=int, default=1,
                        help="recon: every n-th object of the split only (a quicker screen)")
    parser.add_argument("--configs", default="none;default",
                        help="recon / temple: fit settings, ';'-separated (module docstring)")
    parser.add_argument("--corrections", default="none,hull",
                        help="recon / temple: corrections, comma-separated")
    parser.add_argument("--points-of", choices=("final", "planning"), default="final",
                        help="recon / temple: score the final reconstruction (one cold fit of "
                             "FitConfig.final_steps on every image) or the last planning fit's "
                             "prediction (the warm starts chained over the images)")
    parser.add_argument("--capture", default="runs/temple", help="temple: imported capture")
    parser.add_argument("--frames", default=None,
                        help="temple: comma-separated frame indices (default: a replay's)")
    parser.add_argument("--frames-planner", default="active-hof",
                        help="temple: the planner whose replay gives the frames")
    parser.add_argument("--points", type=int, default=20000,
                        help="temple: reconstruction points (plan's default)")
    parser.add_argument("--fit", default=None,
                        help="plan / cost / demo: the -fit planners' fit setting (default: theirs)")
    parser.add_argument("--meshes", default=str(REAL),
                        help="plan: a mesh folder (as data build --meshes reads)")
    parser.add_argument("--mesh", default=str(REAL / "mug-pybullet-mug/mesh.obj"),
                        help="cost: the mesh")
    parser.add_argument("--planners", default=None,
                        help="plan / cost: comma-separated planners")
    parser.add_argument("--views", type=int, default=8, help="cost: views per episode")
    parser.add_argument("--episodes", type=positive_int, default=3,
                        help="cost: episodes per planner (the planners take turns)")
    parser.add_argument("--cpu", action="store_true",
                        help="cost: time by the process's CPU time instead of the wall clock")
    parser.add_argument("--size", type=int, default=128, help="image side (plan's default)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seeds", type=positive_int, default=1,
                        help="plan: episodes per mesh, seeds --seed, --seed + 1, ... (3: Table "
                             "II-b's 18 episodes on real-dev)")
    parser.add_argument("--coverage", type=float, default=0.8, help="demo: the target")
    parser.add_argument("--threads", type=int, default=None, help="torch threads")
    parser.add_argument("--repeats", type=int, default=300, help="products: calls timed")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.planners is None:
        args.planners = ("active-hof,active-hof-hull,active-hof-fit,active-hof-hull-fit"
                         if args.what in ("plan", "demo") else "active-hof,active-hof-fit,"
                         "active-hof-hull,active-hof-hull-fit")
    run = {"recon": recon, "temple": temple, "plan": plan_table, "cost": cost,
           "demo": demo, "products": products}[args.what]
    print(json.dumps(run(args)))


if __name__ == "__main__":
    main()
