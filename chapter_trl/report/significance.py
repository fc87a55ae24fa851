"""What a per-cell comparison can claim: the exact Mann-Whitney test, the Benjamini-Hochberg
correction over a report's comparisons, and the smallest shift a cell could have detected.

Why these: a cell holds 3-10 seeds a side, too few for the normal approximation of the
Mann-Whitney U, and eval scores tie (runs that never learn share the random policy's score, runs
that never converge share the budget), which scipy's exact method does not allow for. The exact
distribution here is the permutation distribution of the rank sum with midranks, counted over
every split of the pooled runs into the two groups: exact for any sample and any ties. A report
tests ~100 comparisons; at a 5% level, five of them "differ" by chance, so nothing is named before
a correction for the whole family (Benjamini-Hochberg: the expected share of false discoveries
among the named stays below 5%)."""

from __future__ import annotations

import functools
import math

import numpy as np

ALPHA = 0.05  # the level of the corrected p (q) below which an effect is named
POWER = 0.8  # the power at which ``detectable_shift`` reads a cell's smallest visible effect
POWER_DRAWS = 4000


def _doubled_midranks(values: np.ndarray) -> np.ndarray:
    """Twice the midranks (1-based) of ``values``: integers, so the rank sums count exactly."""
    order = np.argsort(values, kind="stable")
    sorted_values = values[order]
    ranks = np.empty(len(values), dtype=np.int64)
    start = 0
    while start < len(values):
        end = start
        while end + 1 < len(values) and sorted_values[end + 1] == sorted_values[start]:
            end += 1
        ranks[order[start : end + 1]] = start + end + 2  # 2 * mean of (start+1 .. end+1)
        start = end + 1
    return ranks


def _rank_sum_counts(doubled: np.ndarray, n: int) -> np.ndarray:
    """counts[s]: the number of n-subsets of the pooled runs whose doubled ranks sum to s."""
    total = int(doubled.sum())
    exact_in_float = math.comb(len(doubled), n) <= 2**52
    counts = np.zeros((n + 1, total + 1), dtype=float if exact_in_float else object)
    counts[0, 0] = 1
    for r in doubled:
        r = int(r)
        counts[1:, r:] = counts[1:, r:] + counts[:-1, : total + 1 - r]
    return counts[n]


def mann_whitney(x, y) -> float:
    """The exact two-sided Mann-Whitney p of samples ``x`` and ``y``: under "both come from one
    distribution" every split of the pooled values into groups of len(x) and len(y) is equally
    likely, and p = min(1, 2 min(P(R <= r), P(R >= r))) for x's rank sum r (midranks for ties),
    the convention of scipy's exact test and of its ``permutation_test``. 1.0 where every value
    is the same (nothing to tell apart)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if len(x) == 0 or len(y) == 0:
        raise ValueError("the Mann-Whitney test needs at least one value a side")
    pooled = np.concatenate([x, y])
    doubled = _doubled_midranks(pooled)
    observed = int(doubled[: len(x)].sum())
    counts = _rank_sum_counts(doubled, len(x))
    total = math.comb(len(pooled), len(x))  # every split, whatever its rank sum
    below = float(counts[: observed + 1].sum() / total)
    above = float(counts[observed:].sum() / total)
    return min(1.0, 2 * min(below, above))


def smallest_p(n_x: int, n_y: int) -> float:
    """The smallest two-sided p the exact test can give for these counts (no ties): every run of
    one side above every run of the other, 2 / C(n_x + n_y, n_x). At 3 seeds a side it is 0.10,
    so such a pair cannot be named at 5% whatever its runs do."""
    return min(1.0, 2 / math.comb(n_x + n_y, n_x))


def benjamini_hochberg(pvalues) -> list[float]:
    """Benjamini-Hochberg adjusted p-values (q), in the given order: q_(i) = min over j >= i of
    p_(j) m / j, capped at 1. An effect with q < ``ALPHA`` is named, which keeps the expected
    share of false discoveries among the named below ``ALPHA`` (for independent or positively
    dependent tests)."""
    p = np.asarray(pvalues, dtype=float)
    m = len(p)
    if m == 0:
        return []
    order = np.argsort(p, kind="stable")
    scaled = p[order] * m / np.arange(1, m + 1)
    adjusted = np.minimum.accumulate(scaled[::-1])[::-1]
    out = np.empty(m)
    out[order] = np.minimum(adjusted, 1.0)
    return out.tolist()


@functools.cache
def _no_tie_pvalues(n_x: int, n_y: int) -> np.ndarray:
    """The exact two-sided p for each Mann-Whitney U = 0 .. n_x n_y of x over y, without ties."""
    counts = _rank_sum_counts(2 * np.arange(1, n_x + n_y + 1), n_x).astype(float)
    # doubled rank sum 2R -> U = R - n_x (n_x + 1) / 2; the counts sit at even indices
    offset = n_x * (n_x + 1)
    by_u = counts[offset::2][: n_x * n_y + 1]
    cdf = np.cumsum(by_u) / by_u.sum()
    sf = np.cumsum(by_u[::-1])[::-1] / by_u.sum()
    return np.minimum(1.0, 2 * np.minimum(cdf, sf))


@functools.cache
def detectable_shift_in_sd(n_x: int, n_y: int, alpha: float = ALPHA, power: float = POWER) -> float:
    """The smallest shift d, in units of the runs' standard deviation, of a normal sample of
    n_y runs against one of n_x that the exact two-sided Mann-Whitney test at ``alpha`` detects
    with probability ``power``; inf where no shift can be (``smallest_p`` >= ``alpha``).
    By simulation: ``POWER_DRAWS`` seeded draws, the same draws for every d (so the power is
    monotone in d), bisected to 0.01."""
    if smallest_p(n_x, n_y) >= alpha:
        return math.inf
    rng = np.random.default_rng(0)
    x = rng.standard_normal((POWER_DRAWS, n_x))
    y = rng.standard_normal((POWER_DRAWS, n_y))
    pvalues = _no_tie_pvalues(n_x, n_y)

    def detected(d: float) -> float:
        u = (x[:, :, None] > y[:, None, :] + d).sum((1, 2))  # no ties: continuous draws
        return float(np.mean(pvalues[u] <= alpha))

    lo, hi = 0.0, 1.0
    while detected(hi) < power:
        lo, hi = hi, 2 * hi
    while hi - lo > 0.01:
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if detected(mid) < power else (lo, mid)
    return hi


def pooled_sd(groups) -> float:
    """The within-group standard deviation pooled over ``groups`` (each group's own mean taken
    out): the spread of runs that share a strategy, not the gaps between strategies. NaN with
    fewer than two values beyond the groups' count."""
    groups = [np.asarray(g, dtype=float) for g in groups if len(g)]
    dof = sum(len(g) for g in groups) - len(groups)
    if dof < 1:
        return float("nan")
    return math.sqrt(sum(float(((g - g.mean()) ** 2).sum()) for g in groups) / dof)
