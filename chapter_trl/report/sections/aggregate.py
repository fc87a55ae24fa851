"""Across tasks: rliable's IQM of the normalised score and performance profiles, over the groups of
cells a report compares."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from chapter_trl.report.io import (
    Design,
)
from chapter_trl.report.plots import (
    plot_profiles,
)
from chapter_trl.report.sections.buffer_size import capacity_cells
from chapter_trl.report.stats import (
    bootstrap_interval,
    common_seeds,
    iqm_over_draws,
)
from chapter_trl.strategies import STRATEGIES, parse_strategy


def aggregate(design: Design, runs, scores, fig_dir: Path, group: str = "") -> str:
    """IQM of the normalised score with stratified-bootstrap CIs, and performance profiles, over
    two groups of cells: those where all 8 strategies apply, and all cells for the 4 without H.
    ``group`` names the cells' group in a report over several studies (``study_groups``)."""
    from rliable import metrics

    groups = [
        (
            "cells with all 8 strategies",
            [c for c, spec in design.cells.items() if set(spec["strategies"]) == set(STRATEGIES)],
            STRATEGIES,
        ),
        (
            "all cells, strategies without H",
            list(design.cells),
            [s for s in STRATEGIES if "h" not in parse_strategy(s)],
        ),
    ]
    out = []
    for title, group_cells, strategies in groups:
        group_cells = [c for c in group_cells if all(design.applies(c, s) for s in strategies)]
        out += [f"### IQM of the normalised score: {title}" + (f", {group}" if group else ""), ""]
        if not group_cells:  # the design itself has none: no run will fill it
            names = ", ".join(f"`{s}`" for s in strategies)
            out += [f"Cells: none (no cell of the study runs all of {names}).", ""]
            continue
        score_dict = {}
        for strategy in strategies:
            seeds = common_seeds([(c, strategy) for c in group_cells], runs)
            seeds = [s for s in seeds if all((c, strategy, s) in scores for c in group_cells)]
            if len(seeds) >= 2:
                score_dict[strategy] = np.array(
                    [[scores[(c, strategy, s)] for c in group_cells] for s in seeds]
                )
        out.append(f"Cells: {', '.join(group_cells)}.")
        if not score_dict:
            out += ["Not enough runs yet (each strategy needs 2+ seeds in every cell).", ""]
            continue
        out.append("")
        out.append("| strategy | seeds | IQM [95% CI] |")
        out.append("| --- | ---: | --- |")
        for strategy, matrix in score_dict.items():
            point, lo, hi = bootstrap_interval(matrix, metrics.aggregate_iqm, iqm_over_draws)
            out.append(f"| `{strategy}` | {matrix.shape[0]} | {point:.2f} [{lo:.2f}, {hi:.2f}] |")
        missing = [s for s in strategies if s not in score_dict]
        if missing:
            out.append("")
            out.append(
                f"Left out (fewer than 2 seeds finished in every cell): {', '.join(missing)}."
            )
        tag = re.sub(r"[^0-9A-Za-z]+", "_", group).strip("_")
        name = f"profiles_{tag + '_' if tag else ''}{len(strategies)}.png"
        path = plot_profiles(score_dict, fig_dir / name, title + (f", {group}" if group else ""))
        out.append("")
        out.append(f"![performance profiles]({path.parent.name}/{path.name})")
        out.append("")
    return "\n".join(out)


def compared_cells(design: Design) -> Design:
    """The cells that compare strategies on a task, which Table 1 and the aggregates are over:
    every cell but those of a capacity sweep (shown by capacity in their own section), unless the
    report has nothing else (``study=buffer_size`` on its own)."""
    sweep = {cell for caps in capacity_cells(design).values() for _, cell in caps}
    rest = [c for c in design.cells if c not in sweep]
    return design.subset(rest) if rest else design


def study_groups(design: Design) -> list[tuple[str, Design]]:
    """(title, design) of each group an aggregate is made over: the one study, or, in a report
    over several, each study's cells and then all of them together."""
    names = design.studies()
    if len(names) == 1:
        return [("", design)]
    groups = [
        (f"study `{name}`", design.subset(c for c in design.cells if design.study_of[c] == name))
        for name in names
    ]
    return [*groups, (f"studies {', '.join(f'`{n}`' for n in names)} together", design)]
