"""Memory of the training loader: what loading N objects adds to the process, with and without
handing freed heap pages back to the system (``release_freed_memory``), in the same run.

Each variant loads the same objects in a fresh process and reports the growth of its resident
memory. Extrapolated to the dataset, the figure says whether training fits the machine's RAM
(``data/train-wide``, 5049 objects, held 21 GB before the trim).

    python benchmarks/load_memory.py --data data/train-wide --objects 200

It ends with one JSON line: ``mb_per_object_untrimmed``, ``mb_per_object_trimmed`` and both
extrapolated to the dataset's train split (``gb_dataset_untrimmed``, ``gb_dataset_trimmed``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path


def _resident_mb() -> float:
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * 4096 / 1e6


def _child(data: Path, objects: int, trim: bool) -> dict:
    """Load ``objects`` train objects spread over the dataset; the growth of resident memory."""
    from activehof.data.store import Dataset
    from activehof.model import torch_dataset
    from activehof.model.config import get_preset

    if not trim:  # the loader as it was: no trimming
        torch_dataset.release_freed_memory = lambda: None
    ds = Dataset(data)
    train_ids = ds.object_ids("train")
    ids = train_ids[:: max(1, len(train_ids) // objects)][:objects]
    fov = torch_dataset.field_of_view_deg(ds.intrinsics)
    config = dataclasses.replace(get_preset("cpu-dense").model, fov_x_deg=fov[0],
                                 fov_y_deg=fov[1])
    before = _resident_mb()
    torch_dataset.load_objects(ds, ids, config, progress=False)
    grown = _resident_mb() - before
    return {"objects": len(ids), "train_objects": len(train_ids), "mb": grown,
            "mb_per_object": grown / len(ids)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="dataset folder")
    ap.add_argument("--objects", type=int, default=200, help="objects loaded per variant")
    ap.add_argument("--child", choices=("trimmed", "untrimmed"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_child(args.data, args.objects, args.child == "trimmed")))
        return
    rows = {}
    for variant in ("untrimmed", "trimmed"):
        out = subprocess.run([sys.executable, __file__, "--data", str(args.data), "--objects",
                              str(args.objects), "--child", variant],
                             check=True, capture_output=True, text=True).stdout
        rows[variant] = json.loads(out.strip().splitlines()[-1])
    n_train = rows["trimmed"]["train_objects"]
    print(f"{rows['trimmed']['objects']} objects of {args.data} ({n_train} train objects)")
    print(f"{'loader':>10} {'MB added':>9} {'MB/object':>10} {'GB for the train split':>23}")
    for variant, row in rows.items():
        print(f"{variant:>10} {row['mb']:>9.0f} {row['mb_per_object']:>10.2f} "
              f"{row['mb_per_object'] * n_train / 1e3:>23.1f}")
    print(json.dumps({
        "mb_per_object_untrimmed": round(rows["untrimmed"]["mb_per_object"], 3),
        "mb_per_object_trimmed": round(rows["trimmed"]["mb_per_object"], 3),
        "gb_dataset_untrimmed": round(rows["untrimmed"]["mb_per_object"] * n_train / 1e3, 2),
        "gb_dataset_trimmed": round(rows["trimmed"]["mb_per_object"] * n_train / 1e3, 2)}))


if __name__ == "__main__":
    main()
