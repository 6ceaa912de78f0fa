"""Is the real scans' gap in their textures or in their shapes? Swap the textures and see.

The shipped model's IoU at k = 4 is 0.58 on the procedural test split and 0.27 on the six real
scans of ``shared/data/real-dev``, rendered by the same simulated camera. The scans differ in
two ways: their shapes (a duck, a drill, a banana; a mustard bottle unlike the procedural
ones) and their photographed textures. This script renders the same meshes three ways and
evaluates each like ``activehof eval recon``:

* ``scan``: the meshes as shipped, with their textures;
* ``grey``: every vertex a uniform grey (0.6): no texture at all;
* ``paint``: the procedural classes' own paint (a random base colour and value-noise pattern,
  ``activehof.objects.textures.decorate``), seeded per object: textures like the training
  renders'.

If the IoU rose with ``paint``, the gap would be the textures (and photo-like augmentation
the lever); if it stays, it is the shapes. Datasets go to ``--work`` (built once, then
resumed); the same render settings as ``activehof data build`` (48 views, 128 px).

    python benchmarks/texture_swap.py                       # real-dev, ~2 min on 2 cores
    python benchmarks/texture_swap.py --meshes DIR --views 1,4

Prints a table per object and the means, and last one JSON line.
"""

from __future__ import annotations

import argparse
import json
import zlib
from pathlib import Path

import numpy as np
import torch
import trimesh
from determinism import cpu_model  # benchmarks/determinism.py, beside this one

from activehof.data.build import BuildConfig, build_dataset
from activehof.data.sources import mesh_folder_sources
from activehof.data.store import Dataset
from activehof.model.evaluate import evaluate_recon
from activehof.model.predictor import load_model
from activehof.objects.mesh import load_mesh
from activehof.objects.textures import decorate, random_color, to_rgba8

ROOT = Path(__file__).resolve().parents[1]
GREY = 0.6


def recoloured(mesh: trimesh.Trimesh, how: str, seed: int) -> trimesh.Trimesh:
    """The mesh's geometry with per-vertex colours: uniform grey, or procedural paint."""
    plain = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    if how == "grey":
        colors = np.full((len(plain.vertices), 3), GREY)
    else:
        rng = np.random.default_rng(seed)
        colors = decorate(plain.vertices, plain.vertex_normals, rng, random_color(rng),
                          "noise", 0.05, plain.bounds.mean(0), np.array([1.0, 0.0, 0.0]), 0.02)
    plain.visual = trimesh.visual.ColorVisuals(plain, vertex_colors=to_rgba8(colors))
    return plain


def mesh_folder(meshes: Path, how: str, work: Path) -> Path:
    """The folder of meshes to build: the originals, or recoloured copies as PLY in ``work``."""
    if how == "scan":
        return meshes
    out = work / f"meshes-{how}"
    for source in mesh_folder_sources(meshes):
        target = out / source.object_id / "mesh.ply"
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            mesh = recoloured(load_mesh(source.path), how, zlib.crc32(source.object_id.encode()))
            mesh.export(target)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--meshes", type=Path, default=ROOT.parent / "shared/data/real-dev")
    parser.add_argument("--work", type=Path, default=ROOT / "runs" / "texture-swap")
    parser.add_argument("--model", default="default")
    parser.add_argument("--views", default="1,4", help="k values, comma-separated (1,4)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (2)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    ks = [int(k) for k in args.views.split(",")]
    model, _ = load_model(args.model, device="cpu")
    results: dict[str, dict] = {}
    for how in ("scan", "grey", "paint"):
        folder = mesh_folder(args.meshes, how, args.work)
        data = args.work / f"data-{how}"
        build_dataset(data, mesh_folder_sources(folder), BuildConfig(), progress=False)
        results[how] = evaluate_recon(model, Dataset(data), ks, progress=False)
    print(f"CPU: {cpu_model()}; {args.meshes}, model {args.model}")
    for k in ks:
        print(f"\nk = {k}: IoU per object (scan / grey / paint)")
        rows = {how: {r["object"]: r for r in res["rows"] if r["k"] == k}
                for how, res in results.items()}
        print("| object | scan | grey | paint |\n|---|---|---|---|")
        for oid in rows["scan"]:
            print(f"| {oid} | " + " | ".join(f"{rows[h][oid]['iou']:.3f}" for h in rows) + " |")
        print("| **mean IoU / F-score@1 %** | " + " | ".join(
            f"{res['per_k'][k]['iou']:.3f} / {res['per_k'][k]['fscore']:.3f}"
            for res in results.values()) + " |")
    print(json.dumps({"meshes": str(args.meshes), "cpu": cpu_model(), "per_k": {
        how: {str(k): {m: round(res["per_k"][k][m], 4) for m in ("iou", "fscore")} for k in ks}
        for how, res in results.items()}}))


if __name__ == "__main__":
    main()
