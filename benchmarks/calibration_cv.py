"""Cross-validate the calibrated stop on calibration episodes of *training* objects.

Reads the episodes ``activehof calibrate --work DIR`` cached (DIR/calibration-units), splits
the objects into thirds, and for each third fits a calibration (:func:`fit_planner`, itself
split conformal: estimate on half of the other two thirds, margins on the rest) and stops the
held-out third's episodes with it. Per target: the share of held-out episodes that stopped at
true coverage >= the target, the views at the stop over the views the episode needed to reach
it (an episode where the bound never fired counts the view limit), and the share capped. No
test object, real scan or capture is read: choosing the evidence this way leaves the test
split for the report.

    python benchmarks/calibration_cv.py runs/calibration-v3 --planner active-hof \\
        --features own,views,own_change,target_change,outside_masks
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from activehof.model.calibration import (
    EVIDENCE_FIELDS,
    FEATURES,
    Evidence,
    Trajectory,
    features_of,
    fit_planner,
)

TARGETS = (0.7, 0.8, 0.9)


def episodes(folder: Path, planner: str) -> list[Trajectory]:
    """The cached calibration episodes of ``planner`` (training objects only)."""
    out = []
    for path in sorted((folder / "calibration-units").glob(f"*__{planner}__*.json")):
        unit = json.loads(path.read_text())
        if unit["params"]["source"]["split"] != "train":
            raise SystemExit(f"{path}: not a training object; refusing to select on it")
        result = unit["result"]
        if result.get("evidence") and None not in result["evidence"]:
            # Episodes cached before format 3 lack the newer fields: NaN, refused if asked for.
            out.append(Trajectory([Evidence(**{f: e.get(f, math.nan) for f in EVIDENCE_FIELDS})
                                   for e in result["evidence"]],
                                  list(result["coverage_true"]),
                                  unit["params"]["source"]["object_id"]))
    return out


def cross_validate(trajectories: list[Trajectory], features: tuple[str, ...], repeats: int,
                   max_views: int) -> dict[float, tuple[float, float, float]]:
    """{target: (share stopped at >= target, views ratio, share capped)}."""
    groups = sorted({t.group for t in trajectories})
    tallies: dict[float, list[tuple[bool, int, int, bool]]] = {a: [] for a in TARGETS}
    for repeat in range(repeats):
        order = list(np.random.default_rng(repeat).permutation(groups))
        thirds = [set(order[i::3]) for i in range(3)]
        for held in thirds:
            calibration = fit_planner([t for t in trajectories if t.group not in held], 0.1,
                                      seed=repeat, features=features)
            for t in (t for t in trajectories if t.group in held):
                est, sig = calibration.scores(t.evidence)
                true = np.asarray(t.true)
                for alpha in TARGETS:
                    q = calibration.quantile(alpha)
                    fired = (np.flatnonzero(est - q * sig >= calibration.level(alpha) - 1e-12)
                             if math.isfinite(q) else np.array([], int))
                    reach = np.flatnonzero(true >= alpha - 1e-12)
                    needed = int(reach[0]) + 1 if len(reach) else max_views
                    if len(fired):
                        tallies[alpha].append((bool(true[fired[0]] >= alpha - 1e-12),
                                               int(fired[0]) + 1, needed, False))
                    else:
                        tallies[alpha].append((bool(true[-1] >= alpha - 1e-12), max_views,
                                               needed, True))
    return {a: (float(np.mean([r[0] for r in rows])),
                sum(r[1] for r in rows) / sum(r[2] for r in rows),
                float(np.mean([r[3] for r in rows]))) for a, rows in tallies.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("work", type=Path, help="the --work folder of `activehof calibrate`")
    parser.add_argument("--planner", default="active-hof")
    parser.add_argument("--features", default=",".join(FEATURES),
                        help="evidence fields, comma-separated (default: all)")
    parser.add_argument("--repeats", type=int, default=6, help="random thirds (6)")
    parser.add_argument("--max-views", type=int, default=20)
    args = parser.parse_args()
    features = tuple(f.strip() for f in args.features.split(",") if f.strip())
    found = episodes(args.work, args.planner)
    if found and np.isnan(features_of([e for t in found for e in t.evidence], features)).any():
        raise SystemExit(f"{args.work}: its episodes lack some of {features}; rerun them")
    if len(found) < 6:
        raise SystemExit(f"{args.work}: {len(found)} episodes of {args.planner}; need 6")
    result = cross_validate(found, features, args.repeats, args.max_views)
    print(f"{args.planner}, {len(found)} episodes, features {','.join(features)}")
    for alpha, (reached, ratio, capped) in result.items():
        print(f"  {alpha:.0%}: stopped at >= target {reached:.0%}, views / needed {ratio:.2f}, "
              f"capped {capped:.0%}")


if __name__ == "__main__":
    main()
