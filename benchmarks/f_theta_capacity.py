"""How well can f_theta itself represent a surface? theta fitted directly, per object.

The hypernetwork can at best produce, for each object, the theta that fits its surface best.
This benchmark finds that theta by gradient descent (Adam on theta alone, no image, no g2) for
procedural objects and for several f_theta architectures, with the training loss (the Chamfer
loss in output units on unit-ball samples), and reports the reconstruction metrics of
``activehof eval recon`` (IoU on 32^3, Chamfer-L1, F-score@1 %). It tells whether the mapping
MLP's capacity or the loss limits the learned prior (with 11 views on the procedural test split
the model trained with 512 points reached IoU 0.52 and F-score 0.44, the shipped `default`,
fine-tuned with 2048, 0.57 and 0.51: docs/model.md).

    python benchmarks/f_theta_capacity.py --quick          # ~70 s on 2 cores
    python benchmarks/f_theta_capacity.py --hidden 1024 128,128,128 --steps 3000 --points 2048

The first row, ``ceiling``, scores a second sample of each true surface: what a perfect
reconstruction gets from these metrics at this many points. Ends with one JSON line:
{"ceiling" | "<hidden>": {"iou", "fscore", "chamfer_l1_mm", "n_theta"}, ...}.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import torch
import trimesh

from activehof.model.config import ModelConfig
from activehof.model.evaluate import reconstruction_metrics
from activehof.model.losses import chamfer_loss
from activehof.model.network import MultiHOF, sample_unit_ball
from activehof.objects.mesh import sample_surface
from activehof.objects.procedural import CLASSES, generate


def test_meshes(n_objects: int, seed: int) -> list[trimesh.Trimesh]:
    """Procedural objects cycling the classes (seed, seed + 1, ... per class)."""
    return [generate(CLASSES[i % len(CLASSES)], seed + i // len(CLASSES))
            for i in range(n_objects)]


def surface_pools(meshes: list[trimesh.Trimesh], n_points: int, seed: int) -> list[np.ndarray]:
    """Surface points (n_points, 3) of each mesh: the truth each theta is fitted to."""
    return [sample_surface(mesh, n_points, seed=seed + i)[0] for i, mesh in enumerate(meshes)]


def ceiling(meshes: list[trimesh.Trimesh], pools: list[np.ndarray], seed: int
            ) -> list[dict[str, float]]:
    """The metrics of a perfect reconstruction: a second, independent sample of each true
    surface, as many points as the truth. Finite samples keep IoU and F-score below 1 (4096
    points: IoU 0.71, F-score 0.63; 10000: 0.90 and 0.91 on these objects)."""
    again = surface_pools(meshes, len(pools[0]), seed + 10_000)
    return [reconstruction_metrics(a, t) for a, t in zip(again, pools, strict=True)]


def fit(hidden: tuple[int, ...], pools: list[np.ndarray], steps: int, n_points: int,
        lr: float, seed: int) -> tuple[list[dict[str, float]], int]:
    """Fit one theta per object; returns the metrics of each fitted f_theta and |theta|."""
    torch.manual_seed(seed)
    net = MultiHOF(ModelConfig(image_size=32, mode="canonical", f_hidden=hidden))
    scale = net.config.output_scale_m
    offset = torch.tensor(net.config.output_offset_m)
    theta = torch.nn.Parameter(net.theta0.detach().repeat(len(pools), 1))
    optimizer = torch.optim.Adam([theta], lr=lr)
    targets = torch.tensor(np.stack(pools), dtype=torch.float32)
    gen = torch.Generator().manual_seed(seed)
    for step in range(steps):
        for group in optimizer.param_groups:  # cosine to 10 %, as the trainer's schedule
            group["lr"] = lr * (0.1 + 0.45 * (1 + math.cos(math.pi * step / steps)))
        x = sample_unit_ball(len(pools), n_points, gen)
        pick = torch.randint(targets.shape[1], (n_points,), generator=gen)
        loss = chamfer_loss(net.apply_f(theta, x), (targets[:, pick] - offset) / scale)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        x = sample_unit_ball(len(pools), targets.shape[1], gen)
        pred = (net.apply_f(theta, x) * scale + offset).numpy()
    return ([reconstruction_metrics(p, t) for p, t in zip(pred, pools, strict=True)],
            net.n_theta)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hidden", nargs="+", default=["1024", "128,128", "128,128,128"],
                    help="f_theta hidden widths to compare, each a comma list")
    ap.add_argument("--objects", type=int, default=12)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--points", type=int, default=512, help="points per step (the trainer's)")
    ap.add_argument("--eval-points", type=int, default=10000,
                    help="true and predicted points scored (eval recon's: 10000)")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="6 objects, 800 steps")
    args = ap.parse_args()
    if args.quick:
        args.objects, args.steps = 6, 800
    meshes = test_meshes(args.objects, args.seed)
    pools = surface_pools(meshes, args.eval_points, args.seed)
    print(f"{args.objects} objects, {args.steps} Adam steps on theta alone, "
          f"{args.points} points per step; metrics on {args.eval_points} points")
    print(f"{'f_theta hidden':>16} {'|theta|':>8} {'IoU':>6} {'F@1%':>6} {'CD-L1 mm':>9}")
    summary = {}
    runs = [("ceiling", None)] + [(spec, tuple(int(h) for h in spec.split(",")))
                                  for spec in args.hidden]
    for name, hidden in runs:
        if hidden is None:
            rows, n_theta = ceiling(meshes, pools, args.seed), 0
        else:
            rows, n_theta = fit(hidden, pools, args.steps, args.points, args.lr, args.seed)
        mean = {k: float(np.mean([r[k] for r in rows])) for k in ("iou", "fscore", "chamfer_l1")}
        summary[name] = {"iou": round(mean["iou"], 4), "fscore": round(mean["fscore"], 4),
                         "chamfer_l1_mm": round(1000 * mean["chamfer_l1"], 3),
                         "n_theta": n_theta}
        print(f"{name:>16} {n_theta:>8} {mean['iou']:>6.3f} {mean['fscore']:>6.3f} "
              f"{1000 * mean['chamfer_l1']:>9.2f}", flush=True)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
