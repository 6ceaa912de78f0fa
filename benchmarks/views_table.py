"""Views to 70 / 80 / 90 % true coverage: the table the planning benchmarks print.

``fit_belief.py plan`` and ``planner_options.py`` (beside this file) record, per planner, the
views each episode needed to each level (the view cap where it never got there) and print the
means and their ratio to the oracle's twice: over every episode, and over the episodes where no
planner hit the cap short of the highest level ("uncapped": a mean over capped counts measures
the cap, not the planner).
"""

from __future__ import annotations

import numpy as np

LEVELS = (0.7, 0.8, 0.9)


def views_tables(views: dict[str, list[list[int]]], ids: list[str], cap: int,
                 seconds: dict[str, list[float]] | None = None) -> dict:
    """Print the "all" and (when it differs) "uncapped" tables of ``views`` (planner -> one
    [views to each level] per episode, the oracle's under "oracle"; ``ids`` the episodes'
    object ids) and return both, the per-episode views and the capped objects."""

    def table(rows: np.ndarray, label: str) -> dict[str, dict]:
        oracle = np.mean(np.array(views["oracle"])[rows], axis=0)
        print(f"\n{label}: {int(rows.sum())} episodes\n| planner | views to 70 / 80 / 90 % | "
              f"x oracle |{' s / view |' if seconds else ''}\n|---|---|---|"
              f"{'---|' if seconds else ''}")
        entries = {}
        for name, per_episode in views.items():
            mean = np.mean(np.array(per_episode)[rows], axis=0)
            entry = {"views": [round(float(v), 2) for v in mean],
                     "ratio": [round(float(r), 2) for r in mean / oracle]}
            time = ""
            if seconds:
                entry["s_per_view"] = round(float(np.mean(seconds[name])), 3)
                time = f" {entry['s_per_view']:.3f} |"
            entries[name] = entry
            print(f"| {name} | {' / '.join(f'{v:.2f}' for v in mean)} | "
                  f"{' / '.join(f'{r:.2f}' for r in mean / oracle)} |{time}")
        return entries

    capped = np.any([np.array(v)[:, -1] >= cap for v in views.values()], axis=0)
    everything = table(np.ones(len(capped), bool), "all")
    out: dict = {name: {**entry, "per_episode": views[name]} for name, entry in everything.items()}
    out["capped"] = sorted({ids[i] for i in np.flatnonzero(capped)})
    if capped.any() and not capped.all():
        out["uncapped"] = table(~capped, "uncapped")
    return out
