"""Where a belief's plan loses views: each step's choice scored on the true surface.

A planner on a belief (``active-hof``, ``active-hof-hull``, ...) runs its episode as usual
(``--stop true``, seed ``--seed``); beside it an oracle takes in the same images and scores the
same candidates on the true surface. Each step prints the true coverage before the view, the
true new coverage of the chosen view against the best candidate's ("regret": what the choice
left on the table, a share of the true surface) and the planner's own estimate, per mesh; the
table at the end sums the regret by the true coverage it was made at (below 70 %, 70-80 %,
80-90 %). A planner that has the right shape loses nothing; one that is wrong early loses below
70 %, one that calls the object seen too soon loses past its own target::

    OMP_WAIT_POLICY=PASSIVE python benchmarks/gain_regret.py --meshes data/libero-eval \\
        --planners active-hof,active-hof-hull

``--procedural N`` adds the first N held-out objects of Table II (as ``planner_options.py``
takes them), with a table per group. The last line printed is the whole result as JSON.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from determinism import cpu_model  # noqa: E402  (benchmarks/determinism.py, beside this one)
from planner_options import objects  # noqa: E402  (beside this one too)

from activehof.capture.sensor import Observation  # noqa: E402
from activehof.model.predictor import load_predictor  # noqa: E402
from activehof.planning.episode import EpisodeSettings, run_episode  # noqa: E402
from activehof.planning.greedy import CoveragePlanner  # noqa: E402
from activehof.planning.registry import planner_spec  # noqa: E402
from activehof.planning.scene import PlanningScene, episode_views  # noqa: E402

BANDS = ((0.0, 0.7), (0.7, 0.8), (0.8, 0.9))


class Shadowed:
    """``planner``'s choices, each scored by ``oracle`` (fed the same images) on the truth."""

    def __init__(self, planner: CoveragePlanner, oracle: CoveragePlanner):
        self.planner, self.oracle = planner, oracle
        self.name = planner.name
        self.steps: list[dict] = []

    def reset(self, observation: Observation) -> None:
        self.planner.reset(observation)
        self.oracle.reset(observation)

    def update(self, observation: Observation) -> None:
        self.planner.update(observation)
        self.oracle.update(observation)

    def predicted_coverage(self) -> float | None:
        return self.planner.predicted_coverage()

    def next_view(self, candidates: np.ndarray) -> int:
        chosen = self.planner.next_view(candidates)
        self.oracle.next_view(candidates)
        true = self.oracle.gain_fractions()
        self.steps.append({"true_before": round(float(self.oracle.predicted_coverage()), 4),
                           "own_before": round(float(self.planner.predicted_coverage()), 4),
                           "gain": round(float(true[chosen]), 4),
                           "best": round(float(true.max()), 4)})
        return chosen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", type=Path, default=None)
    parser.add_argument("--procedural", type=int, default=0)
    parser.add_argument("--planners", default="active-hof,active-hof-hull")
    parser.add_argument("--model", default="default")
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    predictor = load_predictor(args.model, device="cpu")
    settings = EpisodeSettings(alpha=0.9, stop="true", seed=args.seed)
    print("CPU:", cpu_model(), flush=True)
    out: dict[str, dict[str, dict]] = {}  # group -> planner -> object -> views and steps
    cases = objects(args.meshes, args.procedural)
    if not cases:
        parser.error("nothing to plan on: give --meshes DIR and/or --procedural N")
    for group, object_id, mesh in cases:
        scene = PlanningScene.from_mesh(mesh, args.size, seed=args.seed)
        for name in args.planners.split(","):
            spec = planner_spec(name)
            views = episode_views(scene, spec, settings)
            oracle = planner_spec("oracle").make(scene.viewspace, settings, None,
                                                 scene.ground_truth, None)
            built = spec.make(scene.viewspace, settings, predictor, scene.ground_truth, None)
            if not isinstance(built, CoveragePlanner) or not isinstance(oracle, CoveragePlanner):
                parser.error(f"{name} does not plan coverage on a belief")
            shadowed = Shadowed(built, oracle)
            record = run_episode(shadowed, scene.sensor, views, settings, scene.ground_truth)
            out.setdefault(group, {}).setdefault(name, {})[object_id] = {
                "views": record.views, "steps": shadowed.steps}
            print(group, object_id, name, record.views, " ".join(
                f"[{s['true_before']:.2f} own {s['own_before']:.2f}: {s['gain']:.2f}/"
                f"{s['best']:.2f}]" for s in shadowed.steps), flush=True)
    for group, by_planner in out.items():
        print(f"\n## {group} objects\n\n| planner | regret below 70 % | 70-80 % | 80-90 % | "
              "steps |\n|---|---|---|---|---|")
        for name, by_mesh in by_planner.items():
            steps = [s for m in by_mesh.values() for s in m["steps"]]
            sums = [sum(s["best"] - s["gain"] for s in steps if lo <= s["true_before"] < hi)
                    for lo, hi in BANDS]
            print(f"| {name} | " + " | ".join(f"{v:.2f}" for v in sums) + f" | {len(steps)} |")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
