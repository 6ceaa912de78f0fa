"""Visibility benchmark: exact ray casting vs Katz HPR vs fast batched splatting.

For each real-dev mesh, N points sampled on the surface and V candidate views on the default
viewing space (Fibonacci lattice, D435 intrinsics), it times one call of each method and scores
HPR and fast against exact visibility (precision, recall, F1 over all V x N pairs), all in the
same run. A second table sweeps HPR's gamma at N = 8192, V = 64. The last line is a JSON object.

    python benchmarks/visibility.py            # N in {2k, 8k, 32k}, V in {64, 256}
    python benchmarks/visibility.py --quick    # N = 8192, V = 256 only
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from activehof.geometry.camera import Intrinsics
from activehof.geometry.raycast import MeshRaycaster
from activehof.geometry.viewspace import ViewSpace, fit_radius
from activehof.geometry.visibility import exact_visibility, point_visibility
from activehof.objects.mesh import bounding_radius, load_mesh, object_center, sample_surface

REAL = Path(__file__).resolve().parents[2] / "shared/data/real-dev"
MESHES = ("bottle-ycb-mustard-bottle", "box-ycb-cracker-box", "tool-ycb-power-drill")
K = Intrinsics.realsense_d435()


def scores(pred: np.ndarray, true: np.ndarray) -> dict:
    tp = float(np.sum(pred & true))
    p, r = tp / max(pred.sum(), 1), tp / max(true.sum(), 1)
    return {"precision": round(p, 4), "recall": round(r, 4),
            "f1": round(2 * p * r / max(p + r, 1e-12), 4)}


def timed(fn, repeat: int = 1):
    """(result, best wall time in ms over ``repeat`` calls)."""
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, 1e3 * best


def scene(name: str, n_points: int, n_views: int):
    mesh = load_mesh(REAL / name / "mesh.obj")
    points, _ = sample_surface(mesh, n_points, seed=0)
    center = object_center(mesh)
    space = ViewSpace(tuple(center), fit_radius(bounding_radius(mesh, center), K))
    return mesh, points, space.poses(space.fibonacci(n_views))


def compare(name: str, n_points: int, n_views: int) -> dict:
    mesh, points, poses = scene(name, n_points, n_views)
    raycaster = MeshRaycaster(mesh)
    exact, t_exact = timed(lambda: exact_visibility(raycaster, points, poses, K))
    hpr, t_hpr = timed(lambda: point_visibility(points, poses, K, method="hpr", gamma=2.0))
    # one call: later calls on the same points reuse the cached spacing, normals, orientation
    fast, t_fast = timed(lambda: point_visibility(points, poses, K, method="fast"))
    return {"mesh": name, "N": n_points, "V": n_views, "exact_ms": round(t_exact, 1),
            "hpr_ms": round(t_hpr, 1), "fast_ms": round(t_fast, 1),
            "hpr": scores(hpr, exact), "fast": scores(fast, exact)}


def gamma_sweep(name: str, n_points: int = 8192, n_views: int = 64) -> list[dict]:
    mesh, points, poses = scene(name, n_points, n_views)
    exact = exact_visibility(MeshRaycaster(mesh), points, poses, K)
    rows = []
    for gamma in (1.0, 2.0, 3.0, 4.0):
        hpr, t = timed(lambda g=gamma: point_visibility(points, poses, K, method="hpr", gamma=g))
        rows.append({"mesh": name, "gamma": gamma, "ms_per_view": round(t / n_views, 2),
                     **scores(hpr, exact)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N = 8192, V = 256 only")
    args = parser.parse_args()
    sizes = [(8192, 256)] if args.quick else [(n, v) for n in (2048, 8192, 32768)
                                             for v in (64, 256)]
    print(f"torch threads {torch.get_num_threads()}, cpus {os.cpu_count()}, "
          f"load {os.getloadavg()[0]:.2f}")
    print(f"{'mesh':26s} {'N':>6s} {'V':>4s} | {'exact ms':>9s} {'hpr ms':>8s} {'fast ms':>8s} | "
          f"{'HPR P/R/F1':>20s} | {'fast P/R/F1':>20s}")
    point_visibility(np.random.default_rng(0).random((64, 3)), np.eye(4), K)  # load the kernels
    rows = []
    for n_points, n_views in sizes:
        for name in MESHES:
            r = compare(name, n_points, n_views)
            rows.append(r)
            h, f = r["hpr"], r["fast"]
            print(f"{name:26s} {n_points:6d} {n_views:4d} | {r['exact_ms']:9.0f} "
                  f"{r['hpr_ms']:8.0f} {r['fast_ms']:8.1f} | "
                  f"{h['precision']:.3f} {h['recall']:.3f} {h['f1']:.3f} | "
                  f"{f['precision']:.3f} {f['recall']:.3f} {f['f1']:.3f}", flush=True)
    sweep = []
    if not args.quick:
        print(f"\nHPR gamma sweep (N = 8192, V = 64)\n{'mesh':26s} {'gamma':>5s} "
              f"{'ms/view':>8s} {'P':>6s} {'R':>6s} {'F1':>6s}")
        for name in MESHES:
            for r in gamma_sweep(name):
                sweep.append(r)
                print(f"{name:26s} {r['gamma']:5.0f} {r['ms_per_view']:8.2f} "
                      f"{r['precision']:6.3f} {r['recall']:6.3f} {r['f1']:6.3f}", flush=True)
    print(json.dumps({"benchmark": "visibility", "load": round(os.getloadavg()[0], 2),
                      "rows": rows, "hpr_gamma": sweep}))


if __name__ == "__main__":
    main()
