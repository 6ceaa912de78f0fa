"""Result tables laid out like the paper's, with the paper's numbers beside ours.

A :class:`Table` is plain data (caption, header, rows of strings, notes) that renders to Markdown
and HTML and round-trips through JSON, so an experiment writes it once into its results and the
report re-renders it. :data:`PAPER` holds the numbers of the paper's Tables I-VIII.
"""

from __future__ import annotations

import html
import math
from dataclasses import asdict, dataclass, field

MISSING = "—"

# The paper's numbers (mean, std), transcribed from shared/paper/active-hof.tex.
PAPER: dict[str, dict] = {
    # Table I: (dim, views) -> (entire (mean, std), visible (mean, std)); voxel entropy, bits.
    "I": {(40, 5): ((0.0118, 0.09), (0.0069, 0.06)), (40, 8): ((0.0133, 0.10), (0.0084, 0.07)),
          (40, 11): ((0.0135, 0.09), (0.0090, 0.07)), (80, 5): ((0.0055, 0.05), (0.0033, 0.04)),
          (80, 8): ((0.0061, 0.06), (0.0036, 0.04)), (80, 11): ((0.0066, 0.06), (0.0038, 0.03))},
    # Table II: coverage -> planner -> views (mean, std); true surface coverage.
    "II": {0.7: {"oracle": (2.44, 0.53), "info-gain": (4.72, 3.77), "active-hof": (2.65, 0.67)},
           0.8: {"oracle": (3.18, 0.83), "info-gain": (8.92, 7.05), "active-hof": (5.67, 3.26)},
           0.9: {"oracle": (5.11, 2.64), "info-gain": (16.27, 6.23),
                 "active-hof": (6.33, 2.95)}},
    # Table III: k -> IoU (mean, std), network trained with k <= 4.
    "III": {1: (0.429, 0.12), 2: (0.434, 0.12), 3: (0.436, 0.12), 4: (0.438, 0.11)},
    # Table IV: k -> IoU (mean, std), more views than trained with.
    "IV": {5: (0.439, 0.12), 6: (0.434, 0.11), 7: (0.437, 0.12), 8: (0.436, 0.11),
           9: (0.434, 0.12), 10: (0.435, 0.12), 11: (0.433, 0.11)},
    # Table V: coverage -> mode -> views (mean, std); predicted coverage.
    "V": {0.8: {"static": (2.06, 0.242), "dynamic": (2.02, 0.156)},
          0.85: {"static": (2.15, 0.357), "dynamic": (2.06, 0.242)},
          0.9: {"static": (2.60, 0.538), "dynamic": (2.35, 0.476)},
          0.95: {"static": (3.35, 0.823), "dynamic": (2.75, 0.541)}},
    # Table VI: training class -> IoU on the mug test set for k = 1..7 (means only).
    "VI": {"mug": (0.559, 0.561, 0.560, 0.562, 0.570, 0.569, 0.568),
           "shoe": (0.167, 0.170, 0.174, 0.177, 0.179, 0.180, 0.182)},
    # Table VII: coverage -> training class -> views (mean, std) to cover the true mug surface.
    "VII": {0.7: {"mug": (3.98, 1.01), "shoe": (4.90, 1.84)},
            0.8: {"mug": (6.18, 2.15), "shoe": (7.36, 2.41)},
            0.9: {"mug": (9.04, 2.55), "shoe": (9.86, 2.18)}},
    # Table VIII: shoe type -> views (mean, std) to cover 80 % of the reconstruction.
    "VIII": {"heel": (5.16, 1.21), "sneaker": (5.20, 1.93), "derby": (3.85, 0.64),
             "boot": (6.20, 1.46), "runner": (4.50, 1.24), "kid": (4.50, 1.81)},
}


def fmt(value: float | None, digits: int = 3) -> str:
    """A number with ``digits`` decimals, or the missing mark for None/NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return MISSING
    return f"{value:.{digits}f}"


def fmt_pair(mean: float | None, std: float | None, digits: int = 2,
             std_digits: int | None = None) -> str:
    """``"mean / std"`` as the paper writes it (missing mark when mean is None)."""
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return MISSING
    return f"{fmt(mean, digits)} / {fmt(std, digits if std_digits is None else std_digits)}"


def fmt_paper(pair: tuple[float, float] | None, digits: int = 2,
              std_digits: int | None = None) -> str:
    """A ``(mean, std)`` pair of :data:`PAPER` as :func:`fmt_pair` writes it; the missing mark
    for None (a cell the paper does not have)."""
    if pair is None:
        return MISSING
    mean, std = pair
    return fmt_pair(mean, std, digits, std_digits)


@dataclass
class Table:
    """One result table: ``rows`` are lists of cell strings as long as ``header``."""

    id: str
    """The paper's table number (I..VIII) or another short label."""
    title: str
    """Caption."""
    header: list[str]
    rows: list[list[str]]
    notes: list[str] = field(default_factory=list)
    """Lines printed under the table (how cells were computed, what is missing and why)."""

    def __post_init__(self) -> None:
        for row in self.rows:
            if len(row) != len(self.header):
                raise ValueError(f"table {self.id}: a row has {len(row)} cells for "
                                 f"{len(self.header)} columns: {row}")

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the body."""
        return len(self.rows), len(self.header)

    def to_markdown(self) -> str:
        def line(cells: list[str]) -> str:
            return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

        out = [f"**Table {self.id}.** {self.title}", "", line(self.header),
               "|" + "---|" * len(self.header)]
        out += [line(r) for r in self.rows]
        if self.notes:
            out.append("")
            out += [f"- {n}" for n in self.notes]
        return "\n".join(out) + "\n"

    def to_html(self) -> str:
        esc = html.escape
        head = "".join(f"<th>{esc(c)}</th>" for c in self.header)
        body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>"
                       for r in self.rows)
        notes = "".join(f"<li>{esc(n)}</li>" for n in self.notes)
        return (f"<table><caption><b>Table {esc(self.id)}.</b> {esc(self.title)}</caption>"
                f"<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
                + (f"<ul class='notes'>{notes}</ul>" if notes else ""))

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> Table:
        return cls(data["id"], data["title"], list(data["header"]),
                   [list(r) for r in data["rows"]], list(data.get("notes", [])))
