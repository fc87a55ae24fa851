"""The report itself: its tables and sections as markdown, and ``write_report``."""

from __future__ import annotations

import json
import math
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from chapter_trl.plotting import bitflip_figure, pyplot
from chapter_trl.report.io import (
    FINAL_FRACTION,
    SEED_TABLE,
    STABLE_TAIL_MIN,
    Design,
    join_studies,
    missing_runs,
    read_seed_table,
)
from chapter_trl.report.plots import (
    _plot_profiles,
    plot_curves,
    plot_weight_diagnostics,
)
from chapter_trl.report.significance import (
    ALPHA,
    POWER,
    benjamini_hochberg,
    detectable_shift_in_sd,
    mann_whitney,
    pooled_sd,
    smallest_p,
)
from chapter_trl.report.stats import (
    CellStat,
    _common_seeds,
    _interval,
    _kruskal_p,
    cell_stats,
    final_scores,
    matched_pairs,
    normalised_scores,
    probability_of_improvement,
    ragged_improvement,
    ragged_interval,
    ragged_log_ratio,
    random_score_source,
)
from chapter_trl.runlog import atomic_write_text
from chapter_trl.strategies import STRATEGIES, parse_strategy

MARK = "†"  # the cell holds a run that did not converge, counted at its budget
STABLE_RULE = (
    f"at least {STABLE_TAIL_MIN} evals and at least the last {FINAL_FRACTION:.0%} of the run's "
    "evals, the final score's window"
)
DETECT_SEEDS = 10  # the resolution table's second smallest-shift column: seeds a side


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


def _fmt(value: float) -> str:
    if math.isnan(value):
        return "n/a"
    return f"{value:,.0f}" if abs(value) >= 100 or value == int(value) else f"{value:.3g}"


def _stat_text(stat: CellStat | None) -> str:
    if stat is None:
        return "missing"
    mark = MARK if stat.censored else ""
    return (
        f"{_fmt(stat.median)}{mark} [{_fmt(stat.lo)}, {_fmt(stat.hi)}] ({stat.coverage:.1%}) "
        f"{stat.converged}/{stat.n}"
    )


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
            row.append(_stat_text(stats[strategy][cell]) if cell in stats[strategy] else "N/A")
            if seed_table and cell in SEED_COLUMNS:
                row.append(seed_table.get(strategy, {}).get(SEED_COLUMNS[cell], ""))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _effects(usable, runs, scores, finals) -> list[tuple[float, float, float]]:
    """The effect columns for matched ``usable`` pairs: P(with > without) of the normalised
    score and of the final score, and the geometric mean ratio of steps to the first and to the
    stable convergence, each [95% stratified bootstrap CI]. Pairs of equal seed counts go to
    rliable's bootstrap as seeds x pairs matrices; pairs with different counts (10 in a cheap
    cell, 5 in a dear one) use every seed of each (``ragged_interval``) instead of cutting all
    to the fewest."""
    equal = len({len(seeds) for *_, seeds in usable}) == 1

    def column(value, matrix_stat, ragged_stat):
        pairs = [
            tuple(np.array([value(cell, strategy, k) for k in seeds]) for strategy in (w, wo))
            for cell, wo, w, seeds in usable
        ]
        if not equal:
            return ragged_interval(pairs, ragged_stat)
        with_, without = (np.stack([pair[side] for pair in pairs], axis=1) for side in (0, 1))
        return _interval((with_, without), matrix_stat)

    out = [
        column(
            lambda c, s, k, v=values: v[(c, s, k)], probability_of_improvement, ragged_improvement
        )
        for values in (scores, finals)
    ]
    for unit in ("steps", "stable"):
        out.append(
            column(
                lambda c, s, k, u=unit: runs[(c, s, k)].to_convergence(u)[0],
                lambda a, b: math.exp(np.mean(np.log(a / b))),
                ragged_log_ratio,
            )
        )
    return out


def _effect_cells(effects) -> str:
    """``_effects``' columns as table cells: point [lo, hi], two decimals."""
    return " | ".join(f"{p:.2f} [{lo:.2f}, {hi:.2f}]" for p, lo, hi in effects)


EFFECT_HEADER = (
    "P(with > without), score | P(with > without), final score "
    "| steps to convergence, with / without | steps to stable convergence, with / without"
)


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
        score_p = _kruskal_p(
            cell_runs, strategies, lambda r: scores.get((r.cell, r.strategy, r.seed))
        )
        steps_p = _kruskal_p(cell_runs, strategies, lambda r: r.to_convergence("steps")[0])
        flag = " (coarse)" if ratio > 0.2 else ""
        tails = sorted({r.stable_tail() for r in cell_runs})
        tail = f"{tails[0]}" if len(tails) == 1 else f"{tails[0]}-{tails[-1]}"
        sd = pooled_sd([[scores[k] for k in scores if k[:2] == (cell, s)] for s in strategies])
        lines.append(
            f"| {cell} | {len(cell_runs)} | {_fmt(spacing)} | {_fmt(iqr)} | {ratio:.2f}{flag} "
            f"| {score_p} | {steps_p} | {tail} | {_fmt(sd)} "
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
    return f"{_fmt(k * sd)} ({k:.2f} sd, {seeds} a side)"


def technique_effects(design: Design, runs, scores, finals=None) -> str:
    """C, P, H: with against without on matched cells, as rliable's probability of improvement
    (of the normalised score, and of the final score) and the geometric mean ratio of steps to
    the first and to the stable convergence, each [95% CI]."""
    finals = scores if finals is None else finals
    lines = [
        f"| technique | matched cells | seeds each | {EFFECT_HEADER} |",
        "| --- | --- | ---: | --- | --- | --- | --- |",
    ]
    skipped = 0  # matched cells without 2+ seeds in both (the Missing list names them)
    for letter in "cph":
        usable, left_out = matched_pairs(design, runs, scores, letter)
        skipped += left_out
        if not usable:
            lines.append(f"| {letter.upper()} | none with 2+ matched seeds | | | | | |")
            continue
        counts = sorted({len(seeds) for *_, seeds in usable})
        n = f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
        effects = _effect_cells(_effects(usable, runs, scores, finals))
        lines.append(f"| {letter.upper()} | {len(usable)} | {n} | {effects} |")
    if skipped:
        lines.append("")
        lines.append(
            f"Left out: {skipped} matched cells with fewer than 2 seeds finished in both "
            "(listed under Missing)."
        )
    return "\n".join(lines)


# the metrics each per-cell comparison is tested on, the first the one an effect is named by
TESTED = ("score", "final score", "steps to stable convergence")


@dataclass
class Comparison:
    """One technique in one cell: ``without`` -> ``with_`` over their common ``seeds``, its
    effect columns (``_effects``), and per metric of ``TESTED`` the exact Mann-Whitney p and,
    where the comparison is in that metric's family, its Benjamini-Hochberg q."""

    letter: str
    cell: str
    without: str
    with_: str
    seeds: list[int]
    effects: list[tuple[float, float, float]]
    p: dict[str, float]
    q: dict[str, float] = field(default_factory=dict)

    @property
    def testable(self) -> bool:
        """Whether its seeds allow an exact p below ``ALPHA`` (4+ a side): the family."""
        return smallest_p(len(self.seeds), len(self.seeds)) < ALPHA

    @property
    def verdict(self) -> str:
        """ "helps" or "hurts" where the score's q is below ``ALPHA`` and the final score moves
        the same way (its P(with > without) on the same side of 0.5); "" otherwise."""
        q = self.q.get("score")
        if q is None or q >= ALPHA:
            return ""
        score, final = self.effects[0][0], self.effects[1][0]
        if score > 0.5 and final > 0.5:
            return "helps"
        if score < 0.5 and final < 0.5:
            return "hurts"
        return ""

    def name(self) -> str:
        return f"{self.letter.upper()} on {self.cell} (`{self.without}` -> `{self.with_}`)"


def comparisons(design: Design, runs, scores, finals) -> list[Comparison]:
    """Every technique in every cell where both of a pair ran (2+ common seeds), tested on each
    metric of ``TESTED`` and corrected per metric over the family (``Comparison.testable``)."""
    values = {
        "score": lambda key: scores[key],
        "final score": lambda key: finals[key],
        "steps to stable convergence": lambda key: runs[key].to_convergence("stable")[0],
    }
    out = []
    for letter in "cph":
        usable, _ = matched_pairs(design, runs, scores, letter)
        for pair in usable:
            cell, without, with_, seeds = pair
            p = {
                metric: mann_whitney(
                    [value((cell, with_, k)) for k in seeds],
                    [value((cell, without, k)) for k in seeds],
                )
                for metric, value in values.items()
            }
            effects = _effects([pair], runs, scores, finals)
            out.append(Comparison(letter, cell, without, with_, seeds, effects, p))
    family = [c for c in out if c.testable]
    for metric in TESTED:
        for c, q in zip(family, benjamini_hochberg([c.p[metric] for c in family]), strict=True):
            c.q[metric] = q
    return out


def _p_text(c: Comparison, metric: str) -> str:
    """ "p (q)" with two significant digits; q is "-" outside the family."""
    q = c.q.get(metric)
    return f"{c.p[metric]:.2g} ({'-' if q is None else f'{q:.2g}'})"


def cell_effects(design: Design, runs, scores, finals) -> tuple[str, list[Comparison]]:
    """Each technique in each cell, so that no aggregate hides a cell where it hurts: the
    effect columns of ``technique_effects`` for one pair at a time, each tested metric's exact
    p (and its corrected q), and the verdict. Returns the table and the comparisons."""
    found = comparisons(design, runs, scores, finals)
    lines = [
        "| technique | cell | without -> with | seeds | P(with > without), score | p (q), score "
        "| P(with > without), final score | p (q), final score "
        "| steps to convergence, with / without | steps to stable convergence, with / without "
        "| p (q), stable steps | named |",
        "| --- | --- | --- | ---: | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c in found:
        score, final, steps, stable = (_effect_cells([e]) for e in c.effects)
        lines.append(
            f"| {c.letter.upper()} | {c.cell} | `{c.without}` -> `{c.with_}` | {len(c.seeds)} "
            f"| {score} | {_p_text(c, TESTED[0])} | {final} | {_p_text(c, TESTED[1])} "
            f"| {steps} | {stable} | {_p_text(c, TESTED[2])} | {c.verdict} |"
        )
    return "\n".join(lines), found


def named_effects(found: list[Comparison]) -> list[str]:
    """The per-cell section's closing sentences: the test, the family, the rule, and what it
    names (or that it names nothing)."""
    family = [c for c in found if c.testable]
    lines = [
        "Each p is the exact two-sided Mann-Whitney test of the pair's runs (the permutation "
        "distribution of the rank sum, midranks for ties; a run that never converged stably "
        "counts at its budget); q is its Benjamini-Hochberg correction over the family of "
        f"{len(family)} of these {len(found)} comparisons whose seeds allow an exact p below "
        f"{ALPHA:g} (4+ a side: at 3 the smallest two-sided p is {smallest_p(3, 3):.2f}, so "
        "those are shown, never named), one family per metric. An effect is named where its "
        f"score's q is below {ALPHA:g} and its final score moves the same way (its P(with > "
        "without) on the same side of 0.5).",
    ]
    for verdict in ("helps", "hurts"):
        named = [c.name() for c in found if c.verdict == verdict]
        lines.append(
            f"Where the technique {verdict}: " + "; ".join(named) + "."
            if named
            else f"No cell where the technique {verdict} survives the correction."
        )
    return lines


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
            seeds = _common_seeds([(c, strategy) for c in group_cells], runs)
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
            point, lo, hi = _interval(matrix, metrics.aggregate_iqm)
            out.append(f"| `{strategy}` | {matrix.shape[0]} | {point:.2f} [{lo:.2f}, {hi:.2f}] |")
        missing = [s for s in strategies if s not in score_dict]
        if missing:
            out.append("")
            out.append(
                f"Left out (fewer than 2 seeds finished in every cell): {', '.join(missing)}."
            )
        tag = re.sub(r"[^0-9A-Za-z]+", "_", group).strip("_")
        name = f"profiles_{tag + '_' if tag else ''}{len(strategies)}.png"
        path = _plot_profiles(score_dict, fig_dir / name, title + (f", {group}" if group else ""))
        out.append("")
        out.append(f"![performance profiles]({path.parent.name}/{path.name})")
        out.append("")
    return "\n".join(out)


def capacity_cells(design: Design) -> dict[str, list[tuple[int, str]]]:
    """{task: [(capacity, cell), ...]} for the tasks whose cells differ in ``replay.capacity``
    (a capacity sweep, as ``study=buffer_size`` runs), capacities ascending."""
    by_task: dict[str, list[tuple[int, str]]] = {}
    for cell, spec in design.cells.items():
        caps = [o.split("=", 1)[1] for o in spec["overrides"] if o.startswith("replay.capacity=")]
        if caps:
            by_task.setdefault(spec["task"], []).append((int(float(caps[-1])), cell))
    return {t: sorted(v) for t, v in by_task.items() if len(v) > 1}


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


def capacity_sweep(design: Design, runs, scores, fig_dir: Path) -> str:
    """Cells of one task that differ in ``replay.capacity``: steps to convergence and normalised
    score against the capacity, one line a strategy (the CER paper's buffer-size figure)."""
    by_task = capacity_cells(design)
    if not by_task:
        return ""
    plt = pyplot()

    out = ["## Buffer size", ""]
    fig, axes = plt.subplots(2, len(by_task), figsize=(4.5 * len(by_task), 6), squeeze=False)
    for j, (task, caps) in enumerate(by_task.items()):
        strategies = [s for s in STRATEGIES if all(design.applies(c, s) for _, c in caps)]
        out.append(f"### {task}")
        out.append("")
        out.append("| strategy | " + " | ".join(f"capacity {c:,}" for c, _ in caps) + " |")
        out.append("| --- |" + " --- |" * len(caps))
        steps = cell_stats(design, runs, "steps")
        for i, strategy in enumerate(strategies):
            cells_text = []
            xs, med, lo, hi, auc = [], [], [], [], []
            for cap, cell in caps:
                stat = steps[strategy].get(cell)
                mine = [scores[k] for k in scores if k[0] == cell and k[1] == strategy]
                text = _stat_text(stat)
                if mine:
                    text += f"; score {np.mean(mine):.2f}"
                cells_text.append(text)
                if stat is not None:
                    xs.append(cap)
                    med.append(stat.median)
                    lo.append(stat.median - stat.lo)
                    hi.append(stat.hi - stat.median)
                    auc.append(np.mean(mine) if mine else np.nan)
            out.append(f"| `{strategy}` | " + " | ".join(cells_text) + " |")
            if xs:
                axes[0, j].errorbar(
                    xs, med, yerr=[lo, hi], marker="o", capsize=3, color=f"C{i}", label=strategy
                )
                axes[1, j].plot(xs, auc, marker="o", color=f"C{i}", label=strategy)
        out.append("")
        for ax in axes[:, j]:
            ax.set_xscale("log")
            ax.set_xlabel("replay capacity")
            if ax.lines:
                ax.legend(fontsize=7)
            else:  # no finished run yet: say so instead of an empty frame
                ax.text(0.5, 0.5, "no runs yet", ha="center", va="center", transform=ax.transAxes)
        axes[0, j].set_ylabel("steps to convergence (median, 95% CI)")
        axes[1, j].set_ylabel("normalised score (mean over seeds)")
        axes[0, j].set_title(task, fontsize=10)
    fig.tight_layout()
    path = fig_dir / "buffer_size.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    out.append(
        "Cells: steps to convergence as in Table 1; score = normalised score, mean over seeds."
    )
    out.append("")
    out.append(f"![buffer size]({path.parent.name}/{path.name})")
    return "\n".join(out)


def bitflip_section(jsonl: Path, fig_dir: Path) -> str:
    """Figure 1 at the sweep's budgets (runs at other budgets, from earlier budget rules, are
    left out), and the design's runs that have not run yet. The design is the one
    ``benchmarks/bitflip.py`` wrote beside its results (``bitflip.design.json``)."""
    rows = [json.loads(line) for line in Path(jsonl).read_text().splitlines() if line.strip()]
    design = read_bitflip_design(jsonl)
    budgets = dict(sorted((int(n), frames) for n, frames in design["budgets"].items()))
    rows = [r for r in rows if budgets.get(r["n"]) == r["budget_frames"]]
    path = bitflip_figure(rows, fig_dir / "bitflip.png")
    lines = [
        "## HER's Figure 1: BitFlip-n",
        "",
        f"From `{jsonl}` (`python benchmarks/bitflip.py`); success = the confirmed 100-episode "
        "rate when a run reached 0.9, else its last eval.",
        "",
        "| n | budget | DQN success per seed | DQN+HER success per seed | DQN+HER frames to 0.9 |",
        "| ---: | ---: | --- | --- | --- |",
    ]
    for n in budgets:
        dqn, her = (_per_seed(rows, n, s, "success") for s in design["methods"].values())
        frames = _per_seed(rows, n, "h", "frames_to_0.9")
        lines.append(f"| {n} | {budgets[n]:,} | {dqn} | {her} | {frames} |")
    lines += ["", f"![BitFlip-n]({path.parent.name}/{path.name})"]
    done = {(r["n"], r["strategy"], r["seed"]) for r in rows}
    missing = []
    for n in budgets:
        for name, strategy in design["methods"].items():
            seeds = [s for s in design["seeds"] if (n, strategy, s) not in done]
            if seeds:
                missing.append(f"{name} n={n} seeds {', '.join(map(str, seeds))}")
    if missing:
        lines += [
            "",
            f"Not run yet: {'; '.join(missing)}. `python benchmarks/bitflip.py` runs them "
            "(and skips the runs above).",
        ]
    return "\n".join(lines)


def read_bitflip_design(jsonl: Path) -> dict:
    """``<results>.design.json``: the sweep's n, seeds, methods and budget per n."""
    path = Path(jsonl).with_suffix(".design.json")
    if not path.exists():
        raise FileNotFoundError(
            f"{path} is missing: the BitFlip sweep's design, which `python benchmarks/bitflip.py "
            f"--report --out {jsonl}` writes beside its results"
        )
    return json.loads(path.read_text())


def _per_seed(rows: list[dict], n: int, strategy: str, field: str) -> str:
    """One field of the runs of (n, strategy), seed by seed: "0.93 / 0.95 / -"."""
    mine = sorted(
        (r for r in rows if r["n"] == n and r["strategy"] == strategy), key=lambda r: r["seed"]
    )
    if not mine:
        return "not run"
    fmt = "{:.2f}" if field == "success" else "{:,}"
    return " / ".join("-" if r[field] is None else fmt.format(r[field]) for r in mine)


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


def weights_section(design: Design, runs, fig_dir: Path) -> list[str]:
    """PER's importance weights per cell with P runs that logged them (none: no section)."""
    parts: list[str] = []
    weights = plot_weight_diagnostics(design, runs, fig_dir)
    if weights:
        parts += [
            "## PER importance weights",
            "",
            "Per cell with P runs (that logged them): the mean and the smallest importance weight "
            "of the sampled batches (`train/is_weight_mean`, `train/is_weight_min`), the median "
            "over seeds. A mean far below 1 shrinks every update by that factor: normalised by "
            "the buffer's largest weight (`replay.weight_norm=buffer`, TorchRL's), an audit of "
            "this study's earlier P runs found it at ~1e-3 from their losses; the default, the "
            "sampled batch's largest (`batch`), keeps the batch's largest weight at 1.",
            "",
        ]
        for cell, path in weights:
            parts += [f"![{cell} weights]({path.parent.name}/{path.name})", ""]
    return parts


def _seed_counts(design: Design) -> str:
    """The design's seeds a cell as prose: "3 seeds", or a range "5-10 seeds"."""
    counts = sorted({spec["seeds"] for spec in design.cells.values()})
    low, high = counts[0], counts[-1]
    if low != high:
        return f"{low}-{high} seeds"
    return "1 seed" if low == 1 else f"{low} seeds"


def _random_score_text(cell: str, random: float | None, runs, measured: dict | None) -> str:
    """A cell's random-policy score and, where its runs' warm-ups (the usual source) ended no
    episode, where it comes from instead: the random policy measured over whole episodes, or
    nothing, which leaves the cell unscored; or that the cell has no run yet."""
    cell_runs = [r for (c, _, _), r in runs.items() if c == cell]
    source = random_score_source(cell_runs, measured)
    if not cell_runs:
        return f"{cell} (no run yet)"
    if source in ("success", "warm-up"):
        return f"{cell} {random:.1f}"
    if source == "measured":
        return (
            f"{cell} {random:.1f} (no episode ended in the warm-up: the mean of "
            f"{measured['episodes']} whole episodes of the uniform random policy, "
            f"`{measured['command']}`)"
        )
    return (
        f"{cell} (none: no episode ended in the warm-up, so the cell is not scored; "
        f"`python -m chapter_trl.report.random_policy <its study folder>` measures it)"
    )


def technique_section(design: Design, runs, scores, finals) -> list[str]:
    """Each technique's effect over matched cells (of each group, ``study_groups``, of the
    compared cells), then in each cell, naming where it hurts."""
    per_cell, found = cell_effects(design, runs, scores, finals)
    overall = []
    for title, group in study_groups(compared_cells(design)):
        if title:
            overall += [f"### Over matched cells: {title}", ""]
        overall += [technique_effects(group, runs, scores, finals), ""]
    return [
        "## Per technique",
        "",
        "Score: the normalised area under the eval curve; final score: the mean of the last "
        f"{FINAL_FRACTION:.0%} of the evals on the same scale. Steps to stable convergence: to "
        "the first eval of the run's closing stretch at the threshold or above, where that "
        f"stretch holds {STABLE_RULE} (the first crossing counts an eval that may fall back). A "
        "run that did not converge counts at its budget. Intervals: rliable's stratified "
        "bootstrap at a nominal 95%; with "
        f"{_seed_counts(compared_cells(design))} a cell, a percentile bootstrap covers less than "
        "its nominal level. Where matched cells have "
        "different seed counts (seeds each: a range), each counts all of its seeds (the same "
        "statistics and bootstrap, resampled within each cell).",
        "",
        *overall,
        "### Per cell",
        "",
        "Each technique in each cell where both strategies ran (a pair of strategies that differ "
        "by that letter alone), so that an aggregate does not hide a cell where it hurts.",
        "",
        per_cell,
        "",
        *named_effects(found),
        "",
    ]


UNRECORDED = "not recorded"  # runs from before the summary recorded its CPU


def _cpu_field(value) -> str:
    """A recorded CPU field as text: a list of ISA flags joined, anything else as it is."""
    return ", ".join(value) if isinstance(value, list) else str(value)


# the recorded fields that change a run's arithmetic: two CPUs that differ in one are two kinds
ARITHMETIC_FIELDS = ("isa", "torch_capability", "blas")


def _cpu_kinds(cpus: list[dict]) -> Callable[[dict], str]:
    """A function naming the CPU kind of each of ``cpus`` in the report: a kind is a model and
    its ``ARITHMETIC_FIELDS`` ("AMD EPYC" names both a Zen 2 with AVX2 and a Zen 5 with
    AVX-512), named by the model where one kind has it, else by the model and the fields that
    tell its kinds apart. A field some of a model's runs did not record (summaries from before
    it was recorded) is unknown, not different, so it does not split that model."""
    common: dict[str, set] = {}
    for cpu in cpus:
        common.setdefault(cpu["model"], set(ARITHMETIC_FIELDS)).intersection_update(cpu)

    def key(cpu: dict) -> tuple[str, ...]:
        fields = [f for f in ARITHMETIC_FIELDS if f in common[cpu["model"]]]
        return (cpu["model"], *(_cpu_field(cpu[f]) for f in fields))

    keys = dict.fromkeys(map(key, cpus))  # in order of first appearance
    labels = {}
    for k in keys:
        twins = [t for t in keys if t[0] == k[0]]
        differ = [i for i in range(1, len(k)) if len({t[i] for t in twins}) > 1]
        labels[k] = f"{k[0]} ({'; '.join(k[i] for i in differ)})" if differ else k[0]
    return lambda cpu: labels[key(cpu)]


def machines_section(design: Design, runs) -> list[str]:
    """Per cell, how many of its runs ran on each CPU kind, as each run's summary records it
    (``chapter_trl.machine.cpu_info``): the same seed gives another trajectory on another CPU
    kind, so a run reproduces only on its own kind, and a reader sees which cells mix kinds."""
    ordered = sorted(runs.items())
    kind_of = _cpu_kinds([r.summary["cpu"] for _, r in ordered if r.summary.get("cpu")])
    kinds: dict[str, dict[str, list]] = {}  # CPU kind -> field -> the values its runs record
    counts: dict[str, Counter] = {}
    for (cell, _, _), run in ordered:
        cpu = run.summary.get("cpu")
        kind = UNRECORDED
        if cpu:
            kind = kind_of(cpu)
            fields = kinds.setdefault(kind, {})
            for key, value in cpu.items():
                if key != "model" and value not in fields.setdefault(key, []):
                    fields[key].append(value)
        counts.setdefault(cell, Counter())[kind] += 1
    if not counts:
        return []
    columns = [*kinds, *([UNRECORDED] if any(UNRECORDED in c for c in counts.values()) else [])]
    lines = [
        "## Machines",
        "",
        "Runs per CPU kind, from each run's `summary.json` (`cpu`). The same seed gives another "
        "trajectory on another CPU kind (float rounding differs between BLAS paths), so a run "
        "reproduces on its own kind only; the seeds of a cell are independent draws on any.",
        "",
        "| cell | " + " | ".join(columns) + " |",
        "| --- |" + " ---: |" * len(columns),
    ]
    for cell in design.cells:
        if cell in counts:
            lines.append(f"| {cell} | " + " | ".join(str(counts[cell][m]) for m in columns) + " |")
    lines.append("")
    labels = {"isa": "ISA", "torch_capability": "torch dispatch", "blas": "BLAS", "torch": "torch"}
    for kind, fields in kinds.items():
        recorded = [
            f"{label} {' or '.join(map(_cpu_field, fields[key]))}"
            for key, label in labels.items()
            if fields.get(key)
        ]
        lines.append(f"- {kind}: {'; '.join(recorded)}.")
    return [*lines, ""]


def write_report(
    study_dir: Path,
    seed_table: Path | None = SEED_TABLE,
    bitflip: Path | None = None,
    also: tuple[Path, ...] = (),
) -> Path:
    """Write ``<study_dir>/report.md`` and ``<study_dir>/figures/``; returns the report's path.
    ``also``: further study folders whose cells the report shows beside ``study_dir``'s
    (``join_studies``)."""
    study_dir = Path(study_dir)
    dirs = [study_dir, *map(Path, also)]
    design, runs, notes = join_studies(dirs)
    compared = compared_cells(design)
    fig_dir = study_dir / "figures"
    fig_dir.mkdir(exist_ok=True)
    seeds = seed_table and read_seed_table(seed_table)
    scores, randoms = normalised_scores(design, runs)
    finals = final_scores(runs, randoms)
    expected = sum(len(s["strategies"]) * s["seeds"] for s in design.cells.values())
    missing = missing_runs(design, runs)
    names = design.studies()
    parts = [
        f"# Study `{design.name}`" + "".join(f" with `{n}`" for n in names[1:]),
        "",
        f"Made by `python -m chapter_trl.report {study_dir}"
        + "".join(f" --with {d}" for d in dirs[1:])
        + (f" --bitflip {bitflip}" if bitflip is not None else "")
        + "` from the run folders under "
        + ", ".join(f"`{d}/runs`" for d in dirs)
        + f" ({len(runs)} of {expected} runs finished). Run or complete the "
        + ("study with " if len(names) == 1 else "studies with ")
        + ", ".join(f"`python recipes/study.py study={n}`" for n in names)
        + ".",
        "",
        *convergence_section(compared, runs, seeds),
        "## Learning curves",
        "",
    ]
    for cell, path in plot_curves(design, runs, fig_dir):
        parts += [f"![{cell}]({path.parent.name}/{path.name})", ""]
    parts += weights_section(design, runs, fig_dir)
    parts += [
        "## Normalised score",
        "",
        "Area under the eval curve over the budget, 0 = the random policy, 1 = the threshold "
        "(see `chapter_trl/report/stats.py`). Random policy's score per cell: "
        + ", ".join(
            _random_score_text(c, v, runs, design.random_policy.get(c)) for c, v in randoms.items()
        )
        + ".",
        "",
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
        *technique_section(design, runs, scores, finals),
        "## Across tasks",
        "",
    ]
    for title, group in study_groups(compared):
        parts += [aggregate(group, runs, scores, fig_dir, title), ""]
    sweep = capacity_sweep(design, runs, scores, fig_dir)
    if sweep:
        parts += [sweep, ""]
    if bitflip is not None:
        parts += [bitflip_section(bitflip, fig_dir), ""]
    parts += machines_section(design, runs)
    parts += ["## Missing", ""]
    parts += [f"- {m}" for m in missing] or ["Nothing: every cell has all its seeds."]
    if notes:
        parts += ["", "Folders not used:", ""] + [f"- {n}" for n in notes]
    path = study_dir / "report.md"
    text = "\n".join(parts) + "\n"
    atomic_write_text(path, text)
    for figure in fig_dir.glob("*.png"):  # an earlier report's, that this one does not show
        if f"{fig_dir.name}/{figure.name}" not in text:
            figure.unlink()
    return path
