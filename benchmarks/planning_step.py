"""Planning-step benchmark: one Active-HOF step with fast visibility vs the paper-faithful HPR.

One step is what the dynamic planner does between two captures: ``update`` (encode the new image,
predict N points from all codes, visibility of the past and the 64 reference views on the new
prediction, voxel bookkeeping) and ``next_view`` (visibility of n candidates, gains, argmax).
The same step is timed three ways in one run, on the same scene and candidates:

* **ours**: ``active_hof_planner`` with ``visibility="fast"`` (batched z-buffer, numba);
* **reference**: the same planner with ``visibility="hpr"``: Katz HPR per view, Qhull through
  scipy, as Pred-NBV does; Open3D's ``hidden_point_removal`` is timed per view beside it when
  ``import open3d`` works;
* **exact**: the same step with exact ray casting of the true mesh (what an oracle pays).

The network is the shipped ``default`` model when its weights exist, else an untrained ``fast``
preset network (the cost does not depend on the weights). Its prediction is computed and timed
but the planner is handed N points sampled on the true mesh instead: an untrained network's
blob would give the visibility a point set unlike any real prediction. The same surface points
give the visibility quality of each method against exact ray casting (precision, recall, F1 over
all candidate x point pairs, and over the voxels the planner scores), and the views to 90 % true
coverage of the greedy planner on the true points with each visibility (the paper's oracle,
``stop="true"``).

    OMP_WAIT_POLICY=PASSIVE python benchmarks/planning_step.py  # full grid
    OMP_WAIT_POLICY=PASSIVE python benchmarks/planning_step.py --quick

A cover row times the replanned cover (active-hof-cover) beside the greedy step at N = 4096,
n = 256, and the cover-plus-tour rule (the shortest tour of 8 minimum covers) at the same
sizes. The last line is one JSON object; its top-level numbers are for N = 8192, n = 256.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch starts its OpenMP pool

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from activehof.geometry.visibility import (  # noqa: E402
    Visibility,
    hpr_visibility,
    make_visibility,
    point_visibility,
)
from activehof.geometry.voxels import VoxelGrid, majority_visible  # noqa: E402
from activehof.model import MultiHOF, Predictor, get_preset, load_predictor  # noqa: E402
from activehof.model.predictor import WEIGHTS_DIR  # noqa: E402
from activehof.objects.mesh import load_mesh, sample_surface  # noqa: E402
from activehof.planning.active_hof import ActiveHOFConfig, active_hof_planner  # noqa: E402
from activehof.planning.base import ResampledCandidates, first_view  # noqa: E402
from activehof.planning.belief import ShapeBelief, TrueSurfaceBelief  # noqa: E402
from activehof.planning.cover import ReplannedCoverChoice  # noqa: E402
from activehof.planning.episode import EpisodeSettings, EpisodeViews, run_episode  # noqa: E402
from activehof.planning.greedy import CoveragePlanner  # noqa: E402
from activehof.planning.scene import PlanningScene  # noqa: E402

REAL = Path(__file__).resolve().parents[2] / "shared/data/real-dev"


class TimedStandIn:
    """A Predictor whose network runs (and is timed) but whose points are true-surface samples."""

    def __init__(self, predictor: Predictor, surface: np.ndarray):
        self.predictor, self.surface = predictor, surface
        self.seconds = {"encode": 0.0, "predict": 0.0}

    @property
    def num_views(self) -> int:
        return self.predictor.num_views

    def reset(self, origin: np.ndarray | None = None) -> None:
        self.predictor.reset(origin=origin)

    def add(self, observation) -> None:
        t = time.perf_counter()
        self.predictor.add(observation)
        self.seconds["encode"] += time.perf_counter() - t

    def sample(self, n: int, seed: int = 0) -> np.ndarray:
        t = time.perf_counter()
        self.predictor.sample(n, seed=seed)
        self.seconds["predict"] += time.perf_counter() - t
        return self.surface[:n]


def make_predictor(intrinsics) -> tuple[Predictor, str]:
    if (WEIGHTS_DIR / "default.safetensors").exists():
        return load_predictor("default", device="cpu"), "default"
    config = get_preset("fast").model
    hx, hy = intrinsics.half_fov
    config.fov_x_deg, config.fov_y_deg = math.degrees(2 * hx), math.degrees(2 * hy)
    torch.manual_seed(0)
    return Predictor(MultiHOF(config).eval()), "untrained fast preset"


class TimedBelief:
    """A belief whose visibility adds its time to clock["vis"]; ``exact`` replaces the
    belief's own visibility (ray casting of the true mesh on the predicted points)."""

    def __init__(self, inner: ShapeBelief, clock: dict, exact: Visibility | None = None):
        self.inner, self.clock, self.exact = inner, clock, exact

    def reset(self, observation) -> None:
        self.inner.reset(observation)

    def update(self, observation) -> bool:
        return self.inner.update(observation)

    def points(self) -> np.ndarray:
        return self.inner.points()

    def visibility(self) -> Visibility:
        inner = self.exact or self.inner.visibility()

        def timed(points, poses):
            t = time.perf_counter()
            out = inner(points, poses)
            self.clock["vis"] += time.perf_counter() - t
            return out
        return timed


def time_steps(scene: PlanningScene, predictor: Predictor, surface: np.ndarray, method: str,
               n_cand: int, steps: int, seed: int = 0, cover_alpha: float | None = None,
               cover_order: str = "gain", cover_alternatives: int = 1) -> dict:
    """Median wall ms of ``steps`` planner steps (update + next_view) and their parts.

    cover_alpha: plan with the replanned cover (active-hof-cover) to this target instead of the
    greedy rule, visiting its views in ``cover_order`` and comparing ``cover_alternatives``
    minimum covers by their tour; its solve time (all solves of a step) is then a part of its
    own (``solve_ms``, within ``other_ms``).
    """
    standin = TimedStandIn(predictor, surface)
    choice = (None if cover_alpha is None else
              ReplannedCoverChoice(cover_alpha, order=cover_order,
                                   alternatives=cover_alternatives))
    planner = active_hof_planner(standin, scene.viewspace, ActiveHOFConfig(
        n_points=len(surface), visibility="hpr" if method == "hpr" else "fast"), choice=choice)
    exact = (make_visibility("exact", scene.intrinsics, scene.ground_truth.raycaster)
             if method == "exact" else None)
    clock = {"vis": 0.0}
    planner.belief = TimedBelief(planner.belief, clock, exact)
    source = ResampledCandidates(scene.viewspace, n_cand, seed)
    pose = first_view(scene.viewspace, seed)
    planner.reset(scene.sensor.capture(pose))
    candidates = source(1)
    pose = candidates[planner.next_view(candidates)]
    totals, parts = [], []
    for k in range(2, steps + 2):
        obs = scene.sensor.capture(pose)  # the capture is not part of the planner's step
        candidates = source(k)
        standin.seconds = {"encode": 0.0, "predict": 0.0}
        clock["vis"] = 0.0
        t = time.perf_counter()
        planner.update(obs)
        pose = candidates[planner.next_view(candidates)]
        total = time.perf_counter() - t
        totals.append(total)
        other = total - clock["vis"] - sum(standin.seconds.values())
        solve = choice.last.seconds if choice is not None and choice.last is not None else 0.0
        parts.append([standin.seconds["encode"], standin.seconds["predict"], clock["vis"], other,
                      solve])
    med = np.median(np.array(parts), axis=0) * 1e3
    out = {"ms": round(1e3 * float(np.median(totals)), 1), "encode_ms": round(med[0], 1),
           "predict_ms": round(med[1], 1), "visibility_ms": round(med[2], 1),
           "other_ms": round(med[3], 1), "steps": steps}
    if choice is not None:
        out["solve_ms"] = round(med[4], 1)
        out["solve_ms_max"] = round(1e3 * max(p[4] for p in parts), 1)
    return out


def prf(pred: np.ndarray, true: np.ndarray) -> dict:
    tp = float(np.sum(pred & true))
    p, r = tp / max(pred.sum(), 1), tp / max(true.sum(), 1)
    return {"precision": round(p, 4), "recall": round(r, 4),
            "f1": round(2 * p * r / max(p + r, 1e-12), 4)}


def quality(scene: PlanningScene, surface: np.ndarray, n_cand: int, seed: int = 0) -> dict:
    """P/R/F1 of fast and HPR visibility against exact, per point and per planner voxel."""
    poses = ResampledCandidates(scene.viewspace, n_cand, seed)(1)
    exact = make_visibility("exact", scene.intrinsics, scene.ground_truth.raycaster)(surface,
                                                                                    poses)
    grid = VoxelGrid.bounding_cube(surface, ActiveHOFConfig().resolution)
    flat = grid.flat_index(surface)
    _, inverse = np.unique(flat, return_inverse=True)

    def voxels(vis):
        return majority_visible(vis, inverse, int(inverse.max()) + 1)

    out = {}
    for method in ("fast", "hpr"):
        vis = point_visibility(surface, poses, scene.intrinsics, method=method)
        out[method] = {**prf(vis, exact), "voxel": prf(voxels(vis), voxels(exact))}
    # per-view HPR cost of both Qhull front ends, on a few views
    few = poses[:16, :3, 3]
    t = time.perf_counter()
    hpr_visibility(surface, few)
    out["scipy_hpr_ms_per_view"] = round(1e3 * (time.perf_counter() - t) / len(few), 2)
    try:
        import open3d as o3d
    except ImportError:
        return out
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(surface))
    t = time.perf_counter()
    for c in few:
        radius = float(np.linalg.norm(surface - c, axis=1).max()) * 100.0  # gamma = 2
        cloud.hidden_point_removal(c, radius)
    out["open3d_hpr_ms_per_view"] = round(1e3 * (time.perf_counter() - t) / len(few), 2)
    return out


def views_to_90(scene: PlanningScene, method: str, n_cand: int, seed: int = 0) -> int | None:
    """Views the greedy planner on the true points needs for 90 % true coverage (None: > 20)."""
    planner = CoveragePlanner("oracle", TrueSurfaceBelief(scene.ground_truth, visibility=method))
    views = EpisodeViews(first_view(scene.viewspace, seed),
                         ResampledCandidates(scene.viewspace, n_cand, seed))
    record = run_episode(planner, scene.sensor, views, EpisodeSettings(alpha=0.9, stop="true"),
                         scene.ground_truth)
    return record.views if record.stopped_by == "true" else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N = 8192, n = 256 only")
    parser.add_argument("--mesh", default="tool-ycb-power-drill", help="real-dev mesh name")
    parser.add_argument("--threads", type=int, default=2, help="torch and numba threads")
    parser.add_argument("--steps", type=int, default=7, help="timed steps of ours (median)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    numba.set_num_threads(args.threads)
    sizes = [(8192, 256)] if args.quick else [(n, c) for n in (2048, 8192, 32768)
                                             for c in (64, 256, 1024)]
    mesh = load_mesh(REAL / args.mesh / "mesh.obj")
    scene = PlanningScene.from_mesh(mesh, gt_points=8192, gt_reference=128)
    predictor, model_name = make_predictor(scene.intrinsics)
    print(f"mesh {args.mesh}, model {model_name}, torch/numba threads {args.threads}, "
          f"OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}, cpus {os.cpu_count()}, "
          f"load {os.getloadavg()[0]:.2f}")
    # warm-up: numba's compiled-kernel cache, torch's first convolutions
    time_steps(scene, predictor, sample_surface(mesh, 2048, seed=1)[0], "fast", 16, 1)
    head = (f"{'N':>6s} {'n':>5s} | {'ours ms':>8s} {'enc':>5s} {'pred':>5s} {'vis':>6s} "
            f"{'other':>6s} | {'HPR ms':>8s} {'exact ms':>9s} {'speedup':>7s} | "
            f"{'fast P/R/F1':>20s} {'vox F1':>6s} | {'HPR P/R/F1':>20s} {'vox F1':>6s} | "
            f"{'HPR ms/view':>11s}")
    print(head)
    rows = []
    for n_points, n_cand in sizes:
        surface = sample_surface(mesh, n_points, seed=0)[0]
        ref_steps = 3 if args.quick else 1
        ours = time_steps(scene, predictor, surface, "fast", n_cand, args.steps)
        ref = time_steps(scene, predictor, surface, "hpr", n_cand, ref_steps)
        exact = time_steps(scene, predictor, surface, "exact", n_cand, ref_steps)
        q = quality(scene, surface, n_cand)
        row = {"N": n_points, "n": n_cand, "ours": ours, "reference": ref, "exact": exact,
               "speedup": round(ref["ms"] / ours["ms"], 1), **q}
        rows.append(row)
        f, h = q["fast"], q["hpr"]
        per_view = f"{q['scipy_hpr_ms_per_view']:.1f}"
        if "open3d_hpr_ms_per_view" in q:
            per_view += f" / {q['open3d_hpr_ms_per_view']:.1f}"
        print(f"{n_points:6d} {n_cand:5d} | {ours['ms']:8.1f} {ours['encode_ms']:5.1f} "
              f"{ours['predict_ms']:5.1f} {ours['visibility_ms']:6.1f} {ours['other_ms']:6.1f} | "
              f"{ref['ms']:8.0f} {exact['ms']:9.0f} {row['speedup']:6.1f}x | "
              f"{f['precision']:.3f} {f['recall']:.3f} {f['f1']:.3f} {f['voxel']['f1']:6.3f} | "
              f"{h['precision']:.3f} {h['recall']:.3f} {h['f1']:.3f} {h['voxel']['f1']:6.3f} | "
              f"{per_view:>11s}", flush=True)
    # The replanned cover (issue 15's budget: <= 250 ms per step at n = 256, N = 4096), beside
    # the greedy step on the same points and candidates; to alpha = 1 (all that the candidates
    # can see), so that every step solves a cover (past a lower target there is none to solve).
    surface = sample_surface(mesh, 4096, seed=0)[0]
    greedy = time_steps(scene, predictor, surface, "fast", 256, args.steps)
    cover = time_steps(scene, predictor, surface, "fast", 256, args.steps, cover_alpha=1.0)
    # The cover-plus-tour objective: 8 minimum covers compared by their tour (8 solves a step).
    tour8 = time_steps(scene, predictor, surface, "fast", 256, args.steps, cover_alpha=1.0,
                       cover_order="tour", cover_alternatives=8)
    print(f"N = 4096, n = 256: greedy step {greedy['ms']:.1f} ms, cover step {cover['ms']:.1f} "
          f"ms (solve median {cover['solve_ms']:.1f} ms, max {cover['solve_ms_max']:.1f} ms), "
          f"shortest tour of 8 covers {tour8['ms']:.1f} ms (solves median "
          f"{tour8['solve_ms']:.1f} ms, max {tour8['solve_ms_max']:.1f} ms)")
    n_cand = 256
    views = {m: views_to_90(scene, m, n_cand) for m in ("fast", "hpr", "exact")}
    print(f"views to 90 % true coverage (greedy on the true points, n = {n_cand}): "
          + ", ".join(f"{m} {v if v is not None else '> 20'}" for m, v in views.items()))
    key = next(r for r in rows if (r["N"], r["n"]) == (8192, 256))
    print(json.dumps({"benchmark": "planning_step", "mesh": args.mesh, "model": model_name,
                      "threads": args.threads, "load": round(os.getloadavg()[0], 2),
                      "step_ms_median": key["ours"]["ms"],
                      "reference_ms_median": key["reference"]["ms"],
                      "exact_ms_median": key["exact"]["ms"], "speedup": key["speedup"],
                      "f1": key["fast"]["f1"], "hpr_f1": key["hpr"]["f1"],
                      "greedy_4096_256": greedy, "cover_4096_256": cover,
                      "cover_tour8_4096_256": tour8,
                      "views_to_90": views, "rows": rows}))


if __name__ == "__main__":
    main()
