"""Text shared by the report's sections: numbers as the tables print them, a cell's median and
interval, and the seed counts as prose."""

from __future__ import annotations

import math

from chapter_trl.report.io import (
    Design,
)
from chapter_trl.report.stats import (
    CellStat,
)

MARK = "†"  # the cell holds a run that did not converge, counted at its budget


def fmt(value: float) -> str:
    if math.isnan(value):
        return "n/a"
    return f"{value:,.0f}" if abs(value) >= 100 or value == int(value) else f"{value:.3g}"


def stat_text(stat: CellStat | None) -> str:
    if stat is None:
        return "missing"
    mark = MARK if stat.censored else ""
    return (
        f"{fmt(stat.median)}{mark} [{fmt(stat.lo)}, {fmt(stat.hi)}] ({stat.coverage:.1%}) "
        f"{stat.converged}/{stat.n}"
    )


def seed_counts(design: Design) -> str:
    """The design's seeds a cell as prose: "3 seeds", or a range "5-10 seeds"."""
    counts = sorted({spec["seeds"] for spec in design.cells.values()})
    low, high = counts[0], counts[-1]
    if low != high:
        return f"{low}-{high} seeds"
    return "1 seed" if low == 1 else f"{low} seeds"
