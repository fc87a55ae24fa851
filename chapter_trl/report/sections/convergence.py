"""The seed paper's Table 1: episodes, env steps and env steps to stable convergence per cell."""

from __future__ import annotations

from chapter_trl.report.format import MARK, stat_text
from chapter_trl.report.io import (
    FINAL_FRACTION,
    STABLE_TAIL_MIN,
    Design,
)
from chapter_trl.report.stats import (
    cell_stats,
)
from chapter_trl.strategies import STRATEGIES

STABLE_RULE = (
    f"at least {STABLE_TAIL_MIN} evals and at least the last {FINAL_FRACTION:.0%} of the run's "
    "evals, the final score's window"
)


# our cell -> the seed paper's column (its Table 1 reports episodes to convergence)
SEED_COLUMNS = {
    "CartPole-v1": "CartPole-v0",
    "MountainCar-v0-goal": "MountainCar-v0",
    "LunarLander-v3-goal": "LunarLander-v2",
}


UNITS = {
    "steps": "env steps to convergence",
    "episodes": "episodes to convergence",
    "stable": "env steps to stable convergence",
}


def studied_strategies(design: Design) -> list[str]:
    """The table's rows: the strategies some cell of the study runs, in the usual order."""
    return [s for s in STRATEGIES if any(design.applies(c, s) for c in design.cells)]


def convergence_table(design: Design, runs, unit: str, seed_table=None) -> str:
    stats = cell_stats(design, runs, unit)
    header, align = ["strategy"], ["---"]
    for cell in design.cells:
        header.append(cell)
        align.append("---")
        if seed_table and cell in SEED_COLUMNS:
            header.append(f"seed paper: {SEED_COLUMNS[cell]}")
            align.append("---:")
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(align) + " |"]
    for strategy in studied_strategies(design):
        row = [f"`{strategy}`"]
        for cell in design.cells:
            row.append(stat_text(stats[strategy][cell]) if cell in stats[strategy] else "N/A")
            if seed_table and cell in SEED_COLUMNS:
                row.append(seed_table.get(strategy, {}).get(SEED_COLUMNS[cell], ""))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def convergence_section(design: Design, runs, seeds) -> list[str]:
    """Table 1: episodes, env steps and env steps to stable convergence, per cell."""
    return [
        "## Convergence (the seed paper's Table 1)",
        "",
        "Each cell: median over seeds [an interval for the median] (its exact coverage: the "
        "binomial probability that the population median lies in it; [min, max] where the seeds "
        "are too few to reach 95%) and the seeds that converged (an eval "
        "reaching the task's threshold, confirmed over fresh episodes). "
        f"{MARK}: a run that did not converge counts at its budget. N/A: the study does not run "
        "the strategy on that cell (no goal version of the task)."
        + (
            " The seed paper's columns (one seed, CartPole-v0 solved at 200, LunarLander-v2; N/A "
            "there = not run or did not converge) are beside ours."
            if seeds and any(c in SEED_COLUMNS for c in design.cells)
            else ""
        ),
        "",
        f"### {UNITS['episodes'].capitalize()}",
        "",
        convergence_table(design, runs, "episodes", seeds),
        "",
        f"### {UNITS['steps'].capitalize()}",
        "",
        convergence_table(design, runs, "steps"),
        "",
        f"### {UNITS['stable'].capitalize()}",
        "",
        "To the first eval from which every later eval of the run reaches the threshold, when "
        f"that tail holds {STABLE_RULE} (no confirmation run; the tail each cell needs is in "
        "the resolution table); a run with a shorter tail, or whose last eval is below the "
        "threshold, counts at its budget.",
        "",
        convergence_table(design, runs, "stable"),
        "",
    ]
