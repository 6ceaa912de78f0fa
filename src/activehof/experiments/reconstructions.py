"""The reconstruction unit Experiments 3 and 4 share: one dataset object reconstructed from
k = 1, 2, ... of its views, scored as ``activehof eval recon`` scores it."""

from __future__ import annotations

from activehof.experiments.common import Context, mean_std, predictor
from activehof.experiments.runner import Unit


def recon_unit(params: dict) -> dict:
    """IoU / Chamfer / F-score of one dataset object for every k in ``params["views"]``."""
    from activehof.data.store import Dataset
    from activehof.model.evaluate import evaluate_object

    dataset = Dataset(params["data"])
    oid = params["object_id"]
    n_views = int(dataset.meta(oid)["views"])
    ks = [k for k in params["views"] if k <= n_views]
    net = predictor(params["model"], params["device"])
    rows = [{key: row[key] for key in ("k", "iou", "chamfer_l1", "fscore")}
            for row in evaluate_object(net, dataset, oid, ks, params["points"], params["seed"])]
    return {"rows": rows, "views_available": n_views}


def recon_units(ctx: Context, dataset, ids: list[str], ks, points, model: str, sha: str,
                tag: str = "") -> list[Unit]:
    return [Unit(f"{oid}__recon{tag}", {"data": str(dataset.root.resolve()), "object_id": oid,
                                        "views": list(ks), "points": points, "seed": 0,
                                        "model": model, "model_sha256": sha,
                                        "device": ctx.device})
            for oid in ids]


def iou_by_k(results: list[dict], ks) -> dict:
    """{k: {"iou", "iou_std", "n", "chamfer_l1", "fscore"}} over the objects that have k views."""
    out = {}
    for k in ks:
        rows = [row for r in results for row in r.get("rows", []) if row["k"] == k]
        iou = mean_std(row["iou"] for row in rows)
        out[str(k)] = {"iou": iou[0], "iou_std": iou[1], "n": len(rows),
                       "chamfer_l1": mean_std(row["chamfer_l1"] for row in rows)[0],
                       "fscore": mean_std(row["fscore"] for row in rows)[0]}
    return out
