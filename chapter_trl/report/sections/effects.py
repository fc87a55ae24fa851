"""Each technique's effect: over matched cells, and in each cell with its exact tests, their
correction and what is named."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from chapter_trl.report.format import seed_counts
from chapter_trl.report.io import (
    FINAL_FRACTION,
    Design,
)
from chapter_trl.report.sections.aggregate import compared_cells, study_groups
from chapter_trl.report.sections.convergence import STABLE_RULE
from chapter_trl.report.significance import (
    ALPHA,
    benjamini_hochberg,
    mann_whitney,
    smallest_p,
)
from chapter_trl.report.stats import (
    bootstrap_interval,
    improvement_over_draws,
    log_ratio,
    log_ratio_over_draws,
    matched_pairs,
    probability_of_improvement,
    ragged_improvement,
    ragged_interval,
    ragged_log_ratio,
)


def _effects(usable, runs, scores, finals) -> list[tuple[float, float, float]]:
    """The effect columns for matched ``usable`` pairs: P(with > without) of the normalised
    score and of the final score, and the geometric mean ratio of steps to the first and to the
    stable convergence, each [95% stratified bootstrap CI]. Pairs of equal seed counts go to
    rliable's bootstrap as seeds x pairs matrices; pairs with different counts (10 in a cheap
    cell, 5 in a dear one) use every seed of each (``ragged_interval``) instead of cutting all
    to the fewest."""
    equal = len({len(seeds) for *_, seeds in usable}) == 1

    def column(value, matrix_stat, over_draws, ragged_stat):
        pairs = [
            tuple(np.array([value(cell, strategy, k) for k in seeds]) for strategy in (w, wo))
            for cell, wo, w, seeds in usable
        ]
        if not equal:
            return ragged_interval(pairs, ragged_stat)
        with_, without = (np.stack([pair[side] for pair in pairs], axis=1) for side in (0, 1))
        return bootstrap_interval((with_, without), matrix_stat, over_draws)

    out = [
        column(
            lambda c, s, k, v=values: v[(c, s, k)],
            probability_of_improvement,
            improvement_over_draws,
            ragged_improvement,
        )
        for values in (scores, finals)
    ]
    for unit in ("steps", "stable"):
        out.append(
            column(
                lambda c, s, k, u=unit: runs[(c, s, k)].to_convergence(u)[0],
                log_ratio,
                log_ratio_over_draws,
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
        f"{seed_counts(compared_cells(design))} a cell, a percentile bootstrap covers less than "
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
