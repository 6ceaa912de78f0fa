"""The reconstruction unit Experiments 3 and 4 share: one dataset object reconstructed from
k = 1, 2, ... of its views, scored as ``activehof eval recon`` scores it."""

from __future__ import annotations

from dataclasses import dataclass

from activehof.experiments.common import Context, mean_std, predictor
from activehof.experiments.runner import Unit


@dataclass(frozen=True)
class ReconParams:
    """One dataset object, the numbers of views k to score, the model."""

    data: str
    """The dataset folder (resolved)."""
    object_id: str
    views: tuple[int, ...]
    points: int | None
    seed: int
    model: str
    model_sha256: str
    device: str


@dataclass(frozen=True)
class ReconScore:
    """The scores of one object from its first k views."""

    k: int
    iou: float
    chamfer_l1: float
    fscore: float


@dataclass(frozen=True)
class ReconResult:
    rows: tuple[ReconScore, ...]
    """One per k the object has views for."""
    views_available: int


def recon_unit(params: ReconParams) -> ReconResult:
    """IoU / Chamfer / F-score of one dataset object for every k in ``params.views``."""
    from activehof.data.store import Dataset
    from activehof.model.evaluate import evaluate_object

    dataset = Dataset(params.data)
    oid = params.object_id
    n_views = int(dataset.meta(oid)["views"])
    ks = [k for k in params.views if k <= n_views]
    net = predictor(params.model, params.device)
    rows = tuple(ReconScore(row["k"], row["iou"], row["chamfer_l1"], row["fscore"])
                 for row in evaluate_object(net, dataset, oid, ks, params.points, params.seed))
    return ReconResult(rows, n_views)


def recon_units(ctx: Context, dataset, ids: list[str], ks, points, model: str, sha: str,
                tag: str = "") -> list[Unit[ReconParams]]:
    return [Unit(f"{oid}__recon{tag}", ReconParams(str(dataset.root.resolve()), oid, tuple(ks),
                                                   points, 0, model, sha, ctx.device))
            for oid in ids]


def iou_by_k(results: list, ks) -> dict:
    """{k: {"iou", "iou_std", "n", "chamfer_l1", "fscore"}} over the objects that have k views
    (``results``: of :func:`recon_unit`; failed units count for no k)."""
    out = {}
    for k in ks:
        rows = [row for r in results if isinstance(r, ReconResult) for row in r.rows
                if row.k == k]
        iou = mean_std(row.iou for row in rows)
        out[str(k)] = {"iou": iou[0], "iou_std": iou[1], "n": len(rows),
                       "chamfer_l1": mean_std(row.chamfer_l1 for row in rows)[0],
                       "fscore": mean_std(row.fscore for row in rows)[0]}
    return out
