"""Whether each cell can tell strategies apart: eval spacing against spread, Kruskal-Wallis, the
stable tail, and the smallest shift a pair of the cell could detect."""

from __future__ import annotations

import math

import numpy as np

from chapter_trl.report.format import fmt
from chapter_trl.report.io import (
    Design,
)
from chapter_trl.report.sections.convergence import STABLE_RULE
from chapter_trl.report.significance import (
    ALPHA,
    POWER,
    detectable_shift_in_sd,
    pooled_sd,
    smallest_p,
)
from chapter_trl.report.stats import (
    kruskal_p,
)

DETECT_SEEDS = 10  # the resolution table's second smallest-shift column: seeds a side


def resolution_table(design: Design, runs, scores) -> str:
    """Per cell, whether it can tell strategies apart: the eval spacing (median env steps
    between evals), the spread of steps to convergence across its runs (interquartile range)
    and their ratio (above 1/5 the cell partly measures its eval grid), Kruskal-Wallis
    p-values for "the strategies differ" on the normalised score and on steps to convergence,
    the evals a stable tail needs (``Run.stable_tail``), and the smallest shift of the
    normalised score a pair of the cell could detect (``detectable_shift``)."""
    lines = [
        "| cell | runs | eval spacing (env steps) | steps to convergence, IQR | spacing / IQR "
        "| Kruskal-Wallis p, score | Kruskal-Wallis p, steps | stable tail (evals) "
        "| score's spread (sd) | smallest detectable shift, at its seeds "
        f"| smallest detectable shift, {DETECT_SEEDS} seeds a side |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |",
    ]
    for cell, spec in design.cells.items():
        cell_runs = [r for (c, _, _), r in sorted(runs.items()) if c == cell]
        if not cell_runs:
            continue
        gaps = np.concatenate([np.diff(r.eval_frames) for r in cell_runs])
        spacing = float(np.median(gaps)) if len(gaps) else float("nan")
        steps = np.array([r.to_convergence("steps")[0] for r in cell_runs])
        iqr = float(np.subtract(*np.percentile(steps, [75, 25])))
        ratio = spacing / iqr if iqr > 0 else float("inf")

        strategies = spec["strategies"]
        score_p = kruskal_p(
            cell_runs, strategies, lambda r: scores.get((r.cell, r.strategy, r.seed))
        )
        steps_p = kruskal_p(cell_runs, strategies, lambda r: r.to_convergence("steps")[0])
        flag = " (coarse)" if ratio > 0.2 else ""
        tails = sorted({r.stable_tail() for r in cell_runs})
        tail = f"{tails[0]}" if len(tails) == 1 else f"{tails[0]}-{tails[-1]}"
        sd = pooled_sd([[scores[k] for k in scores if k[:2] == (cell, s)] for s in strategies])
        lines.append(
            f"| {cell} | {len(cell_runs)} | {fmt(spacing)} | {fmt(iqr)} | {ratio:.2f}{flag} "
            f"| {score_p} | {steps_p} | {tail} | {fmt(sd)} "
            f"| {detectable_shift(sd, spec['seeds'])} | {detectable_shift(sd, DETECT_SEEDS)} |"
        )
    return "\n".join(lines)


def detectable_shift(sd: float, seeds: int) -> str:
    """The smallest shift of the normalised score that a pair of ``seeds`` runs a side detects
    with ``POWER`` power at an uncorrected ``ALPHA`` (a lower bound on what the corrected rule
    names), for normal runs of standard deviation ``sd``; "none" where the seeds cannot reach
    ``ALPHA`` at all."""
    k = detectable_shift_in_sd(seeds, seeds)
    if math.isinf(k):
        return f"none ({seeds} a side: p >= {smallest_p(seeds, seeds):.2f})"
    if math.isnan(sd):
        return "n/a"
    return f"{fmt(k * sd)} ({k:.2f} sd, {seeds} a side)"


def resolution_section(design: Design, runs, scores) -> list[str]:
    """``resolution_table`` with what each column means."""
    return [
        "## Can each cell tell strategies apart?",
        "",
        "Eval spacing against the spread of steps to convergence over the cell's runs: where the "
        "spacing is above a fifth of the spread (coarse), steps to convergence partly measure "
        "the eval grid. Kruskal-Wallis tests whether the cell's strategies differ at all (small p: "
        "they do), on the normalised score and on steps to convergence. Stable tail: the evals a "
        f"run's closing stretch needs to count as stable ({STABLE_RULE}). Smallest detectable "
        "shift: the difference of the normalised score between two strategies of the cell that "
        f"the exact Mann-Whitney test at {ALPHA:g} (before the correction, so a lower bound) "
        f"detects with {POWER:.0%} power, for runs spread as the cell's are (normal runs with the "
        "cell's within-strategy standard deviation, by simulation; `chapter_trl/report/"
        "significance.py`): a cell that names no effect saw none larger than that, and the "
        f"last column says what {DETECT_SEEDS} seeds a side would see.",
        "",
        resolution_table(design, runs, scores),
        "",
    ]
