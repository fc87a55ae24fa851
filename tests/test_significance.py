"""The report's tests and correction against scipy, and the naming rule on a synthetic study
whose one real effect is known."""

from __future__ import annotations

import math

import numpy as np
import pytest
from omegaconf import OmegaConf
from scipy import stats

from chapter_trl.report import load_design, load_runs, normalised_scores
from chapter_trl.report.significance import (
    benjamini_hochberg,
    detectable_shift_in_sd,
    mann_whitney,
    smallest_p,
)
from tests.helpers.study_folders import write_run


def _u(x, y):
    return stats.mannwhitneyu(x, y, method="asymptotic").statistic


@pytest.mark.parametrize("n_x,n_y", [(3, 3), (4, 5), (5, 5), (7, 3), (10, 10)])
def test_exact_p_is_scipys_exact_p_without_ties(n_x, n_y):
    rng = np.random.default_rng(n_x * 100 + n_y)
    for shift in (0.0, 0.7, 2.0):
        x, y = rng.normal(size=n_x), rng.normal(size=n_y) + shift
        assert mann_whitney(x, y) == pytest.approx(
            stats.mannwhitneyu(x, y, method="exact").pvalue, rel=1e-12
        )


@pytest.mark.parametrize(
    "x,y",
    [
        ([0, 0, 1, 2, 2], [0, 2, 3, 3, 3, 3]),  # ties within and across the samples
        ([0.0] * 4 + [0.3], [0.0] * 3 + [0.8, 0.9]),  # runs that never learn tie at 0
        ([1.0] * 5, [1.0] * 4 + [0.5]),  # one run apart from ten
        # steps to stable convergence: runs that never converge count at the budget (1000)
        ([300, 450, 1000, 1000, 1000], [150, 200, 260, 1000, 310]),
    ],
)
def test_exact_p_with_ties_and_censoring_is_the_exact_permutation_p(x, y):
    """scipy's exact method assumes no ties; its permutation test over every split is exact
    with them (the same two-sided convention: twice the smaller tail)."""
    expected = stats.permutation_test(
        (x, y), _u, permutation_type="independent", n_resamples=np.inf, alternative="two-sided"
    ).pvalue
    assert mann_whitney(x, y) == pytest.approx(expected, rel=1e-9)


def test_identical_samples_give_one_and_separated_ones_the_smallest_p():
    assert mann_whitney([0.5] * 5, [0.5] * 5) == 1.0
    assert mann_whitney([1, 2, 3, 4], [5, 6, 7, 8]) == smallest_p(4, 4) == 2 / 70
    assert smallest_p(3, 3) == pytest.approx(0.1)


def test_benjamini_hochberg_is_scipys():
    rng = np.random.default_rng(0)
    for p in ([0.01, 0.04, 0.03, 0.5], rng.uniform(size=40) ** 3, [0.2] * 5, [1.0]):
        np.testing.assert_allclose(
            benjamini_hochberg(p), stats.false_discovery_control(p, method="bh"), rtol=1e-12
        )
    assert benjamini_hochberg([]) == []


@pytest.mark.parametrize("n", [4, 5, 10])
def test_detectable_shift_has_the_stated_power(n):
    """Fresh draws (another seed than the function's), scipy's exact test: the power at the
    returned shift is 80% within sampling error, and clearly less at 80% of that shift."""
    d = detectable_shift_in_sd(n, n)
    rng = np.random.default_rng(12345)

    def power(shift, draws=1500):
        x = rng.normal(size=(draws, n))
        y = rng.normal(size=(draws, n)) + shift
        p = stats.mannwhitneyu(x, y, method="exact", axis=1).pvalue
        return float(np.mean(p <= 0.05))

    se = math.sqrt(0.8 * 0.2 / 1500)
    assert abs(power(d) - 0.8) < 4 * se
    assert power(0.8 * d) < 0.8 - 4 * se


def test_three_seeds_a_side_can_detect_no_shift():
    assert detectable_shift_in_sd(3, 3) == math.inf


NULL_CELLS = 12


def _synthetic_study(root, draw: int, seeds: int = 6):
    """Cells N0..N11 where c and baseline draw their runs' levels from one distribution, and
    cell H where c's runs sit 3 standard deviations below baseline's: flat eval curves at that
    level (a run's score and final score are its level)."""
    rng = np.random.default_rng(draw)
    names = [f"N{i}" for i in range(NULL_CELLS)] + ["H"]
    cell = {"recipe": "dqn", "strategies": ["baseline", "c"], "seeds": seeds, "overrides": []}
    OmegaConf.save(
        OmegaConf.create({"name": "null", "cells": {c: {**cell, "task": c} for c in names}}),
        root / "study.yaml",
    )
    for name in names:
        for strategy in ("baseline", "c"):
            shift = -3.0 if (name, strategy) == ("H", "c") else 0.0
            for seed in range(seeds):
                level = 0.5 + 0.1 * (rng.normal() + shift)
                curve = [(100 * (i + 1), level) for i in range(10)]
                write_run(root, name, strategy, seed, converged_at=None, eval_curve=curve)
    design = load_design(root)
    runs, _ = load_runs(root, design)
    scores, randoms = normalised_scores(design, runs)
    return design, runs, scores, randoms


def test_a_synthetic_study_names_its_one_harm_and_none_of_its_nulls(tmp_path, monkeypatch):
    """Over several draws of the synthetic data: the harm is named in every draw and no null
    cell in any, while the nulls' uncorrected p-values fall below 0.05 somewhere (so without
    the correction some would have been named). Bootstrap intervals play no part in the rule:
    a few reps keep the test quick."""
    from chapter_trl.report import comparisons, final_scores
    from chapter_trl.report import stats as report_stats

    monkeypatch.setattr(report_stats, "BOOTSTRAP_REPS", 20)
    uncorrected_nulls = 0
    for draw in range(4):
        root = tmp_path / f"draw{draw}"
        root.mkdir()
        design, runs, scores, randoms = _synthetic_study(root, draw)
        found = comparisons(design, runs, scores, final_scores(runs, randoms))
        named = {c.cell: c.verdict for c in found if c.verdict}
        assert named == {"H": "hurts"}, (draw, named)
        assert all(c.testable and set(c.q) == set(c.p) for c in found)
        uncorrected_nulls += sum(c.p["score"] < 0.05 for c in found if c.cell != "H")
    assert uncorrected_nulls >= 1
