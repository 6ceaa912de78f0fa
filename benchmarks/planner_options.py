"""Views to 70 / 80 / 90 % true coverage of planners with options set: does an option pay?

One episode per object, planner and seed (``--stop true``, ``--seeds`` first views from seed
``--seed``, default one: seed 0, like Table II-b), first on the
real scans of ``--meshes`` (a mesh folder as ``activehof data build --meshes`` reads it:
real-dev, or LIBERO's set from ``benchmarks/libero_objects.py``), then on the first
``--procedural`` held-out objects of Table II (one class after another), and a table of the
mean views to each level and their ratio to the oracle's per group, over every episode and over
those where no planner hit the view cap (``views_table.py``). A planner is a
registered name with options by their flat names (the CLI's flags without ``--``), each after
an ``@`` (``registry.planner_spec``)::

    OMP_WAIT_POLICY=PASSIVE python benchmarks/planner_options.py --meshes \\
        ../shared/data/real-dev --procedural 6 --planners \\
        "active-hof;active-hof@visibility=hpr@resolution=32;active-hof-hull@carve_fraction=0.2"

The last line printed is the whole result as JSON. It decided against planning on the
belief's mask confidence (docs/planning.md, "Planning on the confidence": measured at commit
1d928af, whose ``confidence_weight`` option was then removed).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

import trimesh  # noqa: E402
from determinism import cpu_model  # noqa: E402  (benchmarks/determinism.py, beside this one)
from views_table import LEVELS, views_tables  # noqa: E402  (beside this one too)

from activehof.data.default import recipe_sources  # noqa: E402
from activehof.data.sources import mesh_folder_sources, round_robin  # noqa: E402
from activehof.model.predictor import load_predictor  # noqa: E402
from activehof.objects.mesh import load_mesh  # noqa: E402
from activehof.planning.episode import EpisodeSettings  # noqa: E402
from activehof.planning.registry import planner_spec  # noqa: E402
from activehof.planning.scene import PlanningScene, plan  # noqa: E402


def objects(meshes: Path | None, procedural: int) -> list[tuple[str, str, trimesh.Trimesh]]:
    """(group, id, mesh) of the real scans, then of the procedural held-out objects."""
    out = [("real", s.object_id, load_mesh(str(s.path)))
           for s in mesh_folder_sources(meshes)] if meshes else []
    sources = [s for s in recipe_sources("full") if s.split == "test"]
    out += [("procedural", s.object_id, s.make_mesh())
            for s in round_robin(sources, lambda s: s.class_name)[:procedural]]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--planners", required=True,
                        help="planners separated by ';', each NAME or NAME@option=value@...")
    parser.add_argument("--meshes", type=Path, default=None)
    parser.add_argument("--procedural", type=int, default=0)
    parser.add_argument("--model", default="default")
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, default=1,
                        help="first views per object: seeds --seed, --seed + 1, ...")
    args = parser.parse_args()
    texts = [t for t in args.planners.split(";") if t]
    specs = {"oracle": planner_spec("oracle"), **{t: planner_spec(t) for t in texts}}
    predictor = load_predictor(args.model, device="cpu")
    print("CPU:", cpu_model(), flush=True)
    views: dict[str, dict[str, list[list[int]]]] = {}
    ids: dict[str, list[str]] = {}
    cases = objects(args.meshes, args.procedural)
    for seed in range(args.seed, args.seed + args.seeds):
        settings = EpisodeSettings(alpha=max(LEVELS), stop="true", seed=seed)
        for group, object_id, mesh in cases:
            scene = PlanningScene.from_mesh(mesh, args.size, seed=seed)
            row = {}
            for text, spec in specs.items():
                record, _ = plan(scene, spec, settings, None if text == "oracle" else predictor)
                row[text] = [record.views_to(a) or settings.max_views for a in LEVELS]
                views.setdefault(group, {}).setdefault(text, []).append(row[text])
            ids.setdefault(group, []).append(object_id)
            print(seed, group, object_id, row, flush=True)
    result = {}
    for group, by_planner in views.items():
        print(f"\n## {group} objects")
        result[group] = views_tables(by_planner, ids[group], settings.max_views)
    print(json.dumps({"result": result, "seeds": list(range(args.seed, args.seed + args.seeds))}))


if __name__ == "__main__":
    main()
