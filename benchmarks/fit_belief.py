"""The fitted belief (planning/fitted_belief.py): what the test-time fit buys, and what it costs.

Three measurements, each printed as a table and, last, one JSON line:

* ``recon``: IoU and F-score@1 % at k views (default 4) on a dataset's test split (default
  ``data/real-dev``, the six real scans), for the prediction alone and carved by the masks
  (``--hull``), without a fit and with each fit target (``code``, ``theta``, ``output``);
* ``plan``: views to 70 / 80 / 90 % true coverage (``--stop true``, seed 0, one episode per
  mesh, like Table II-b) of the oracle and the listed planners on every mesh of a folder, and
  their ratio to the oracle's views;
* ``cost``: the planning step (update + next view, default candidates) of ``active-hof`` and
  of the fitted planners on one mesh, median over the steps, and the fit's share of it.

    OMP_WAIT_POLICY=PASSIVE python benchmarks/fit_belief.py recon --data data/real-dev
    OMP_WAIT_POLICY=PASSIVE python benchmarks/fit_belief.py plan --meshes ../shared/data/real-dev
    OMP_WAIT_POLICY=PASSIVE python benchmarks/fit_belief.py cost

The defaults of :class:`~activehof.reconstruction.fitting.FitConfig` were chosen among a few
settings on real-dev and the procedural test split at k = 4, so those figures are in-sample for
that choice; docs/planning.md ("The fitted belief") has the figures and the temple replay.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch starts its OpenMP pool

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from activehof.data.store import Dataset  # noqa: E402
from activehof.model.evaluate import reconstruct_object, reconstruction_metrics  # noqa: E402
from activehof.model.predictor import load_predictor  # noqa: E402
from activehof.objects.mesh import load_mesh  # noqa: E402
from activehof.planning.belief import PredictorLike  # noqa: E402
from activehof.planning.episode import EpisodeSettings  # noqa: E402
from activehof.planning.fitted_belief import FittedPredictor  # noqa: E402
from activehof.planning.scene import PlanningScene, plan  # noqa: E402
from activehof.reconstruction.fitting import FitConfig  # noqa: E402

REAL = Path(__file__).resolve().parents[2] / "shared/data/real-dev"
LEVELS = (0.7, 0.8, 0.9)


def recon(args: argparse.Namespace) -> dict:
    """IoU / F-score at k views, per fit target and correction."""
    dataset = Dataset(args.data)
    base = load_predictor(args.model, device="cpu")
    rows = {}
    for target in ["none", *args.targets.split(",")]:
        predictor: PredictorLike = base
        if target != "none":
            predictor = FittedPredictor(base, replace(FitConfig(), target=target))
        for correction in ("none", "hull"):
            scores, t0 = [], time.perf_counter()
            for oid in dataset.object_ids(args.split):
                preds, true, _ = reconstruct_object(base if target == "none" else predictor,
                                                    dataset, oid, [args.k],
                                                    correction=correction)
                scores.append(reconstruction_metrics(preds[args.k], true))
            fits = predictor.records if isinstance(predictor, FittedPredictor) else []
            rows[f"{target}/{correction}"] = {
                "iou": float(np.mean([s["iou"] for s in scores])),
                "fscore": float(np.mean([s["fscore"] for s in scores])),
                "per_object_iou": [round(s["iou"], 3) for s in scores],
                "fit_ms": round(1e3 * float(np.mean([r.seconds for r in fits])), 1)
                if fits else 0.0,
                "seconds": round(time.perf_counter() - t0, 1)}
    print(f"| fit target | correction | IoU k={args.k} | F-score@1% | fit ms / view set |")
    print("|---|---|---|---|---|")
    for key, row in rows.items():
        target, correction = key.split("/")
        print(f"| {target} | {correction} | {row['iou']:.3f} | {row['fscore']:.3f} | "
              f"{row['fit_ms']:.0f} |")
    return {"recon": rows, "data": str(args.data), "k": args.k}


def meshes(folder: Path) -> list[Path]:
    """One mesh per sub-folder (``mesh.obj``), as the real-dev folder holds them."""
    return sorted(p for p in folder.glob("*/mesh.obj"))


def plan_table(args: argparse.Namespace) -> dict:
    """Views to each level (stop true) per planner and mesh; means and ratios to the oracle."""
    predictor = load_predictor(args.model, device="cpu")
    settings = EpisodeSettings(alpha=max(LEVELS), stop="true", seed=args.seed)
    names = ["oracle", *args.planners.split(",")]
    views: dict[str, list[list[int]]] = {n: [] for n in names}
    seconds: dict[str, list[float]] = {n: [] for n in names}
    for path in meshes(Path(args.meshes)):
        scene = PlanningScene.from_mesh(load_mesh(path), args.size)
        for name in names:
            record, _ = plan(scene, name, settings, None if name == "oracle" else predictor)
            views[name].append([record.views_to(a) or settings.max_views for a in LEVELS])
            seconds[name].append(record.seconds_per_view)
        print(path.parent.name, {n: views[n][-1] for n in names}, flush=True)
    oracle = np.mean(views["oracle"], axis=0)
    out = {}
    print("| planner | views to 70 / 80 / 90 % | x oracle | s / view |")
    print("|---|---|---|---|")
    for name in names:
        mean = np.mean(views[name], axis=0)
        ratio = mean / oracle
        out[name] = {"views": [round(float(v), 2) for v in mean],
                     "ratio": [round(float(r), 2) for r in ratio],
                     "s_per_view": round(float(np.mean(seconds[name])), 3)}
        print(f"| {name} | {' / '.join(f'{v:.2f}' for v in mean)} | "
              f"{' / '.join(f'{r:.2f}' for r in ratio)} | {out[name]['s_per_view']:.3f} |")
    return {"plan": out, "meshes": str(args.meshes)}


def cost(args: argparse.Namespace) -> dict:
    """Median planning step (ms) of each planner on one mesh, and the fit's part of it."""
    predictor = load_predictor(args.model, device="cpu")
    scene = PlanningScene.from_mesh(load_mesh(args.mesh), args.size)
    settings = EpisodeSettings(alpha=0.99, stop="true", max_views=args.views, seed=args.seed)
    out = {}
    for name in args.planners.split(","):
        record, planner = plan(scene, name, settings, predictor)
        step = [s.seconds for s in record.steps[1:]]  # the first view is not planned
        belief = getattr(planner, "belief", None)
        fitted = getattr(getattr(belief, "prediction", belief), "predictor", None)
        fits = fitted.records if isinstance(fitted, FittedPredictor) else []
        out[name] = {"step_ms": round(1e3 * float(np.median(step)), 1),
                     "fit_ms": round(1e3 * float(np.median([r.seconds for r in fits])), 1)
                     if fits else 0.0, "views": record.views}
        print(f"{name}: step {out[name]['step_ms']:.0f} ms (median of {len(step)}), fit "
              f"{out[name]['fit_ms']:.0f} ms", flush=True)
    return {"cost": out, "mesh": str(args.mesh), "threads": args.threads}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("what", choices=("recon", "plan", "cost"))
    parser.add_argument("--model", default="default")
    parser.add_argument("--data", default="data/real-dev", help="recon: dataset folder")
    parser.add_argument("--split", default="test")
    parser.add_argument("--k", type=int, default=4, help="recon: views fed")
    parser.add_argument("--targets", default="output,code,theta", help="recon: fit targets")
    parser.add_argument("--meshes", default=str(REAL), help="plan: folder of NAME/mesh.obj")
    parser.add_argument("--mesh", default=str(REAL / "mug-pybullet-mug/mesh.obj"),
                        help="cost: the mesh")
    parser.add_argument("--planners", default=None,
                        help="plan / cost: comma-separated planners")
    parser.add_argument("--views", type=int, default=8, help="cost: views per episode")
    parser.add_argument("--size", type=int, default=128, help="image side (plan's default)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="torch threads")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.planners is None:
        args.planners = ("active-hof,active-hof-hull,active-hof-fit,active-hof-hull-fit"
                         if args.what == "plan" else "active-hof,active-hof-fit,"
                         "active-hof-hull,active-hof-hull-fit")
    result = {"recon": recon, "plan": plan_table, "cost": cost}[args.what](args)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
