"""The return over training, for cells whose task has no solved score (MinAtar, Atari): the
metric the MinAtar paper plots, each run's evals beside it, and the per-cell tests on it.

Why a section of its own: the report's other metrics stand on a threshold. Steps to
convergence never end on a task without one, and the normalised score's 1 is then the best eval
any run of the cell reached, so it compares runs with the cell's luckiest. The MinAtar paper
(Young & Tian 2019) reports the average return of the training episodes (epsilon-greedy, as the
agent learns), and Atari 100k figures are returns too. So these cells get that return, over the
whole run and over the episodes that ended in the budget's last ``FINAL_FRACTION``, their
evals, and the exact test of each technique on the last stretch's return, plus, where the study
has a cell without replay (a buffer of one transition), replay against none: the paper's two
lines.
"""

from __future__ import annotations

import math

import numpy as np

from chapter_trl.report.format import fmt
from chapter_trl.report.io import FINAL_FRACTION, Design
from chapter_trl.report.significance import (
    ALPHA,
    POWER,
    benjamini_hochberg,
    detectable_shift_in_sd,
    mann_whitney,
    pooled_sd,
    smallest_p,
)
from chapter_trl.report.stats import common_seeds, matched_pairs, probability_of_improvement

REPLAY = "replay"  # the comparison of a cell with replay against its task's cell without


def unsolved_cells(design: Design, runs) -> list[str]:
    """The cells, in the design's order, whose finished runs' task has no solved score."""
    return [
        cell
        for cell in design.cells
        if any(r.summary["threshold"] is None for (c, _, _), r in runs.items() if c == cell)
    ]


def last_stretch_returns(runs, cells) -> dict:
    """{(cell, strategy, seed): the mean training return over the budget's last stretch}."""
    return {key: r.final_training_return() for key, r in runs.items() if key[0] in cells}


def _overrides(spec: dict) -> set[str]:
    """A cell's overrides as the study folder's ``study.yaml`` lists them (``key=value``)."""
    return set(spec.get("overrides") or ())


def without_replay(spec: dict) -> bool:
    """Whether a cell trains without replay: its buffer holds one transition."""
    return "replay.capacity=1" in _overrides(spec)


def replay_pairs(design: Design, runs, cells) -> list[tuple[str, str, str, list[int]]]:
    """(cell without replay, the cell with it, strategy, seeds): a no-replay cell's strategy
    against the same strategy of the cell it differs from by overrides alone (the same recipe
    and task, its overrides a part of the no-replay cell's), over their 2+ common seeds."""
    out = []
    for cell in cells:
        spec = design.cells[cell]
        if not without_replay(spec):
            continue
        for other in cells:
            o = design.cells[other]
            if (
                other == cell
                or without_replay(o)
                or (o["recipe"], o["task"]) != (spec["recipe"], spec["task"])
                or not _overrides(o) <= _overrides(spec)
            ):
                continue
            for strategy in spec["strategies"]:
                if strategy not in o["strategies"]:
                    continue
                seeds = common_seeds([(cell, strategy), (other, strategy)], runs)
                if len(seeds) >= 2:
                    out.append((cell, other, strategy, seeds))
    return out


def _median_range(values: list[float]) -> str:
    values = [v for v in values if not math.isnan(v)]
    if not values:
        return "n/a"
    if len(values) == 1:
        return fmt(values[0])
    return f"{fmt(float(np.median(values)))} [{fmt(min(values))}, {fmt(max(values))}]"


def returns_table(design: Design, runs, cells) -> str:
    """Per cell and strategy: median [min, max] over seeds of the training return (whole run,
    last stretch) and of the eval score (best, last)."""
    lines = [
        "| cell | strategy | seeds | training return, whole run "
        f"| training return, last {FINAL_FRACTION:.0%} of frames | eval, best "
        "| eval, last |",
        "| --- | --- | ---: | --- | --- | --- | --- |",
    ]
    for cell in cells:
        for strategy in design.cells[cell]["strategies"]:
            cell_runs = [r for (c, s, _), r in sorted(runs.items()) if (c, s) == (cell, strategy)]
            if not cell_runs:
                continue
            columns = [
                [r.training_return() for r in cell_runs],
                [r.final_training_return() for r in cell_runs],
                [
                    float(np.max(r.eval_scores)) if len(r.eval_scores) else math.nan
                    for r in cell_runs
                ],
                [float(r.eval_scores[-1]) if len(r.eval_scores) else math.nan for r in cell_runs],
            ]
            lines.append(
                f"| {cell} | `{strategy}` | {len(cell_runs)} | "
                + " | ".join(_median_range(c) for c in columns)
                + " |"
            )
    return "\n".join(lines)


def tests(design: Design, runs, cells) -> list[dict]:
    """Each technique (C, P) in each cell, and replay against none, on the last stretch's
    training return: the exact Mann-Whitney p, the Benjamini-Hochberg q over the comparisons
    whose seeds allow a p below ``ALPHA``, P(with > without), and the smallest shift the pair's
    seeds detect at the pair's spread."""
    values = last_stretch_returns(runs, cells)
    sub = design.subset(cells)
    found = []
    for letter in "cp":
        usable, _ = matched_pairs(sub, runs, values, letter)
        for cell, without, with_, seeds in usable:
            found.append(
                (
                    letter.upper(),
                    cell,
                    f"`{without}` -> `{with_}`",
                    seeds,
                    (cell, with_),
                    (cell, without),
                )
            )
    for bare, other, strategy, seeds in replay_pairs(design, runs, cells):
        name = f"{bare} -> {other} (`{strategy}`)"
        found.append((REPLAY, other, name, seeds, (other, strategy), (bare, strategy)))
    out = []
    for what, cell, pair, seeds, w, wo in found:
        with_ = [values[(*w, k)] for k in seeds]
        without = [values[(*wo, k)] for k in seeds]
        k = detectable_shift_in_sd(len(seeds), len(seeds))
        shift = k if math.isinf(k) else k * pooled_sd([with_, without])
        out.append(
            {
                "what": what,
                "cell": cell,
                "pair": pair,
                "seeds": len(seeds),
                "without": float(np.median(without)),
                "with": float(np.median(with_)),
                "p_improvement": float(probability_of_improvement(np.c_[with_], np.c_[without])),
                "p": mann_whitney(with_, without),
                "testable": smallest_p(len(seeds), len(seeds)) < ALPHA,
                "shift": shift,
            }
        )
    family = [t for t in out if t["testable"]]
    for t, q in zip(family, benjamini_hochberg([t["p"] for t in family]), strict=True):
        t["q"] = q
        if q < ALPHA:
            t["named"] = "helps" if t["p_improvement"] > 0.5 else "hurts"
    return out


def _test_row(t: dict) -> str:
    q = t.get("q")
    shift = t["shift"]
    shown = "none" if math.isinf(shift) else ("n/a" if math.isnan(shift) else fmt(shift))
    return (
        f"| {t['what']} | {t['cell']} | {t['pair']} | {t['seeds']} | {fmt(t['without'])} "
        f"| {fmt(t['with'])} | {t['p_improvement']:.2f} | {t['p']:.2g} "
        f"({'-' if q is None else f'{q:.2g}'}) | {shown} | {t.get('named', '')} |"
    )


def training_return_section(design: Design, runs) -> list[str]:
    """The section (nothing where every cell's task has a solved score)."""
    cells = unsolved_cells(design, runs)
    if not cells:
        return []
    found = tests(design, runs, cells)
    family = [t for t in found if t["testable"]]
    named = {
        v: [f"{t['what']} on {t['cell']} ({t['pair']})" for t in found if t.get("named") == v]
        for v in ("helps", "hurts")
    }
    parts = [
        "## Return over training",
        "",
        "For the cells whose task has no solved score ("
        + ", ".join(cells)
        + "): the mean return of the run's training episodes (epsilon-greedy, as the agent "
        "learns: the metric the MinAtar paper plots), over the whole run and over the episodes "
        f"that ended in the last {FINAL_FRACTION:.0%} of its frames, and its evals (the best and "
        "the last; greedy unless the run's `eval.epsilon` is set). Each: the median over seeds "
        "[min, max].",
        "",
        returns_table(design, runs, cells),
        "",
        f"Tested on the training return of the last {FINAL_FRACTION:.0%} of frames: each "
        "technique in each cell (a pair of strategies that differ by that letter alone) and, "
        "where the study has a cell without replay (a buffer of one transition, learning from "
        "the newest transition only), that cell's strategy against the same strategy with "
        "replay. p: the exact two-sided Mann-Whitney test over the pair's common seeds; q: its "
        f"Benjamini-Hochberg correction over the {len(family)} of these {len(found)} "
        f"comparisons whose seeds allow a p below {ALPHA:g} (4+ a side); named where q < "
        f"{ALPHA:g}. Smallest detectable shift: the difference in return the exact test at "
        f"{ALPHA:g} detects with {POWER:.0%} power at the pair's seeds, for normal runs spread "
        "as the pair's are (within-strategy standard deviation): none below 4 seeds a side.",
        "",
    ]
    if found:
        parts += [
            "| comparison | cell | without -> with | seeds | without, median | with, median "
            "| P(with > without) | p (q) | smallest detectable shift | named |",
            "| --- | --- | --- | ---: | ---: | ---: | ---: | --- | --- | --- |",
            *map(_test_row, found),
            "",
        ]
    else:
        parts += ["No pair has 2+ common seeds yet.", ""]
    for verdict in ("helps", "hurts"):
        parts.append(
            f"Where it {verdict}: " + "; ".join(named[verdict]) + "."
            if named[verdict]
            else f"No comparison where it {verdict} survives the correction."
        )
    return [*parts, ""]
