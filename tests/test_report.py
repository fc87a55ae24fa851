"""The study report on a synthetic study folder: known runs in, checked numbers out."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from chapter_trl.report import (
    MARK,
    cell_stats,
    load_design,
    load_runs,
    median_interval,
    normalised_auc,
    normalised_scores,
    technique_effects,
    thousands,
    write_report,
)
from tests.helpers.study_folders import BUDGET, WARMUP, write_run


def binomial_coverage(n, k):
    """P(x(k) <= median <= x(n+1-k)) for n draws: the number B of draws below the median is
    Binomial(n, 1/2), and the interval misses when B < k or B > n - k."""
    return sum(math.comb(n, j) for j in range(k, n - k + 1)) / 2**n


@pytest.mark.parametrize(
    "n,k,coverage", [(4, 1, 0.875), (5, 1, 0.9375), (6, 1, 0.96875), (10, 2, 0.978515625)]
)
def test_median_interval_takes_order_statistics_at_their_binomial_coverage(n, k, coverage):
    values = np.arange(n, 0, -1) * 10.0  # unsorted on purpose
    median, lo, hi, level = median_interval(values)
    assert median == np.median(values)
    assert (lo, hi) == (10.0 * k, 10.0 * (n + 1 - k))
    assert level == pytest.approx(coverage) == pytest.approx(binomial_coverage(n, k))
    # the narrowest interval that reaches 95%, or [min, max] where none does
    assert binomial_coverage(n, k + 1) < 0.95
    assert level >= 0.95 or k == 1


@pytest.mark.parametrize("n", [4, 5, 10])
def test_median_interval_covers_as_often_as_it_says(n):
    """Simulated seeds from a skewed distribution (log-normal, median 1): the share of intervals
    holding the true median is the stated coverage, within 3 standard errors."""
    rng = np.random.default_rng(n)
    trials = 4000
    hits = 0
    for _ in range(trials):
        _, lo, hi, level = median_interval(rng.lognormal(0.0, 1.0, size=n))
        hits += lo <= 1.0 <= hi
    se = math.sqrt(level * (1 - level) / trials)
    assert abs(hits / trials - level) < 3 * se, (hits / trials, level)


@pytest.fixture
def study(tmp_path):
    """Cell A: baseline and c (3 seeds); cell B: baseline, c, h, ch (3 seeds, one missing)."""
    design = {
        "name": "synthetic",
        "cells": {
            "A": {
                "recipe": "dqn",
                "task": "A",
                "strategies": ["baseline", "c"],
                "seeds": 3,
                "overrides": [],
            },
            "B-goal": {
                "recipe": "dqn",
                "task": "B-goal",
                "strategies": ["baseline", "c", "h", "ch"],
                "seeds": 3,
                "overrides": [],
            },
        },
    }
    OmegaConf.save(OmegaConf.create(design), tmp_path / "study.yaml")
    ramp = [(200, 0.2), (400, 0.6), (600, 1.0)]
    for seed, steps in enumerate([100, 300, 200]):
        write_run(tmp_path, "A", "baseline", seed, converged_at=steps, eval_curve=ramp)
    for seed, steps in enumerate([50, 70, None]):  # seed 2 never converges: counts at 1000
        write_run(
            tmp_path,
            "A",
            "c",
            seed,
            converged_at=steps,
            eval_curve=[(50, 0.9), (600, 1.0)] if steps else [(50, 0.5), (600, 0.5)],
        )
    for strategy in ("baseline", "c", "h", "ch"):
        for seed in range(3 if strategy != "ch" else 2):  # B ch seed 2 missing
            write_run(
                tmp_path,
                "B-goal",
                strategy,
                seed,
                converged_at=500 + 100 * seed,
                eval_curve=ramp,
                random_returns=(-1.0, -3.0),
            )
    # an interrupted run, and an older run of a job (another config hash), neither used
    write_run(tmp_path, "B-goal", "ch", 2, converged_at=None, eval_curve=ramp, stopped=True)
    stale = write_run(tmp_path, "A", "baseline", 0, converged_at=999, eval_curve=ramp, tag="1")
    old = (stale / "summary.json").stat().st_mtime - 100
    import os

    os.utime(stale / "summary.json", (old, old))
    return tmp_path


def test_table_medians_cis_fractions_and_na(study):
    design = load_design(study)
    runs, notes = load_runs(study, design)
    steps = cell_stats(design, runs, "steps")
    a = steps["baseline"]["A"]
    assert (a.median, a.converged, a.n) == (200, 3, 3) and not a.censored
    assert (a.lo, a.hi, a.coverage) == (100, 300, 0.75)  # [min, max] of 3: 1 - 2/8
    c = steps["c"]["A"]
    assert (c.median, c.converged, c.n) == (70, 2, 3) and c.censored
    assert (c.lo, c.hi) == (50, 1000)
    episodes = cell_stats(design, runs, "episodes")
    assert episodes["c"]["A"].median == 7  # 5, 7, 40 (the episodes it ran, at the budget)
    assert "A" not in steps["h"] and "A" not in steps["p"]  # N/A
    assert steps["ch"]["B-goal"].n == 2
    assert any("not finished" in n for n in notes)
    assert any("older run of the same job" in n and "-111111111111" in n for n in notes)


def test_normalised_auc_and_random_score(study):
    design = load_design(study)
    runs, _ = load_runs(study, design)
    scores, randoms = normalised_scores(design, runs)
    assert randoms["A"] == 0.0 and randoms["B-goal"] == -2.0  # warm-up episodes' mean return
    run = runs[("A", "baseline", 0)]
    grid = np.linspace(0, BUDGET, 201)
    expected = np.select([grid >= 600, grid >= 400, grid >= 200], [1.0, 0.6, 0.2], 0.0).mean()
    assert normalised_auc(run, 0.0) == pytest.approx(expected)
    assert scores[("A", "baseline", 0)] == pytest.approx(expected)


def test_technique_effect_on_matched_cells(study):
    design = load_design(study)
    runs, _ = load_runs(study, design)
    scores, _ = normalised_scores(design, runs)
    text = technique_effects(design, runs, scores)
    row = next(line for line in text.splitlines() if line.startswith("| C |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "3"  # A baseline->c, B baseline->c, B h->ch
    assert cells[2] == "2-3"  # each pair with all its matched seeds (B ch has 2, the rest 3)
    # A: c's curves of seeds 0 and 1 lie above every baseline curve, seed 2's (flat at 0.5, never
    # converging) below: P = 6/9; B's are all equal (0.5 each)
    assert cells[3].startswith(f"{(6 / 9 + 0.5 + 0.5) / 3:.2f} [")
    # steps: A's c 50, 70 and the budget against 100, 300, 200 (the ratio of geometric means);
    # B's the same with and without: the mean over the 3 pairs of the log ratios
    log_a = np.mean(np.log([50, 70, BUDGET])) - np.mean(np.log([100, 300, 200]))
    assert cells[5].startswith(f"{math.exp(log_a / 3):.2f} [")


def test_report_file_lists_missing_and_shows_the_seed_paper(study):
    path = write_report(study)
    text = path.read_text()
    assert f"70{MARK} [" in text and " 2/3 |" in text
    assert "- B-goal `ch`: seeds 2" in text
    assert "| `h` | N/A |" in text
    assert "| `p` |" not in text  # no cell runs it: no row
    assert (study / "figures" / "curves_A.png").exists()
    assert "17 of 18 runs finished" in text


def test_step_ticks_read_in_thousands():
    # a 3-inch panel of a 100k budget: "80000" and "100000" ran together
    assert [thousands(x) for x in (0, 2500, 20000, 100000, 1_500_000)] == [
        "0",
        "2.5k",
        "20k",
        "100k",
        "1.5M",
    ]


def _experiment(name: str):
    """A script of ``experiments/`` as a module (they import their siblings by name)."""
    import importlib
    import sys

    folder = str(Path(__file__).resolve().parents[1] / "experiments")
    if folder not in sys.path:
        sys.path.insert(0, folder)
    return importlib.import_module(name)


def test_bitflip_section_shows_the_sweeps_budgets_and_lists_what_has_not_run(tmp_path):
    """Figure 1 from bitflip.py's JSON lines: per n the runs at the sweep's budget (375k at
    n = 50: 2,500 x 50 x 3), seed by seed; earlier budgets left out; the design's missing runs
    listed with the command that runs them. The design is the one the benchmark writes."""
    from chapter_trl.report import bitflip_section

    bitflip = _experiment("bitflip")

    def row(n, strategy, seed, budget, success, frames=None):
        return {
            "n": n,
            "strategy": strategy,
            "seed": seed,
            "budget_frames": budget,
            "success": success,
            "frames_to_0.9": frames,
        }

    rows = [
        row(50, "h", 0, 250_000, 0.2),  # an earlier budget rule's run
        row(50, "h", 1, 375_000, 0.95, 170_000),
        row(50, "h", 0, 375_000, 0.91, 180_000),
        row(40, "baseline", 0, 100_000, 0.0),
        *(
            row(n, strategy, seed, 2500 * n, 0.0)
            for n in (10, 20, 30)
            for strategy in ("baseline", "h")
            for seed in range(3)
        ),
    ]
    jsonl = tmp_path / "bitflip.jsonl"
    jsonl.write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(FileNotFoundError, match="bitflip.design.json is missing"):
        bitflip_section(jsonl, tmp_path)
    bitflip.write_design(jsonl, [50], [1], 2500, 3.0)
    text = bitflip_section(jsonl, tmp_path)
    assert "| 50 | 375,000 | not run | 0.91 / 0.95 | 180,000 / 170,000 |" in text
    assert "| 40 | 100,000 | 0.00 | not run | not run |" in text
    assert "| 64 | 2,235,000 | not run | not run | not run |" in text
    assert "0.20" not in text
    missing = text.split("Not run yet: ")[1].split(". `python experiments/bitflip.py`")[0]
    assert missing.split("; ") == [
        "DQN n=40 seeds 1, 2",
        "DQN+HER n=40 seeds 0, 1, 2",
        "DQN n=50 seeds 0, 1, 2",
        "DQN+HER n=50 seeds 2",
        "DQN n=64 seeds 0, 1, 2",
        "DQN+HER n=64 seeds 0, 1, 2",
    ]
    assert (tmp_path / "bitflip.png").exists()


def test_bitflip_run_of_one_n_draws_figure_1_over_the_whole_sweep(tmp_path, monkeypatch):
    """``bitflip.py --ns 50`` (what a session runs to add seeds) used to redraw the committed
    ``bitflip.png`` with n = 50 alone. The figure takes every n of the sweep at its budget; runs
    at an earlier budget rule stay out of it."""
    bitflip = _experiment("bitflip")
    rows = [
        {"n": n, "strategy": "h", "seed": 0, "budget_frames": bitflip.bitflip_budget(n)}
        | {"success": 0.95, "frames_to_0.9": 1000}
        for n in (10, 20, 50)
    ] + [{"n": 50, "strategy": "h", "seed": 1, "budget_frames": 250_000, "success": 0.3}]
    out = tmp_path / "bitflip.jsonl"
    out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    drawn = {}

    def figure(rows, path):
        drawn["rows"] = rows
        return path

    monkeypatch.setattr(bitflip, "bitflip_figure", figure)
    monkeypatch.setattr("sys.argv", ["bitflip.py", "--ns", "50", "--report", "--out", str(out)])
    bitflip.main()
    assert sorted((r["n"], r["budget_frames"]) for r in drawn["rows"]) == [
        (10, 25_000),
        (20, 50_000),
        (50, 375_000),
    ]


def test_per_runs_get_an_importance_weight_figure(tmp_path):
    design = {
        "name": "weights",
        "cells": {
            "A": {
                "recipe": "dqn",
                "task": "A",
                "strategies": ["baseline", "p"],
                "seeds": 2,
                "overrides": [],
            },
        },
    }
    OmegaConf.save(OmegaConf.create(design), tmp_path / "study.yaml")
    for strategy in ("baseline", "p"):
        for seed in range(2):
            folder = write_run(
                tmp_path, "A", strategy, seed, converged_at=300, eval_curve=[(300, 1.0)]
            )
            if strategy == "p":
                train = folder / "logs" / "scalars" / "train"
                (train / "is_weight_mean.csv").write_text("200,0.5\n400,0.4\n")
                (train / "is_weight_min.csv").write_text("200,0.1\n400,0.05\n")
    text = write_report(tmp_path, seed_table=None).read_text()
    assert "## PER importance weights" in text and "figures/weights_A.png" in text
    assert (tmp_path / "figures" / "weights_A.png").stat().st_size > 0


def test_no_weight_section_without_logged_weights(study):
    text = write_report(study).read_text()
    assert "## PER importance weights" not in text


def _run(curve, threshold=1.0):
    from chapter_trl.report import Run

    frames, values = zip(*curve)
    return Run(
        cell="A",
        strategy="baseline",
        seed=0,
        folder=Path("."),
        summary={"threshold": threshold, "converged": True, "steps_to_convergence": frames[0]},
        budget=BUDGET,
        warmup=WARMUP,
        eval_frames=np.array(frames, float),
        eval_scores=np.array(values, float),
        random_returns=[],
    )


def _flat(start: int, values) -> list[tuple[int, float]]:
    """Evals every 100 frames from ``start``, one a value."""
    return [(start + 100 * i, float(v)) for i, v in enumerate(values)]


@pytest.mark.parametrize(
    "curve,stable,final",
    [
        # a lucky first crossing, a dip, then a tail of 5 (K = 5 for <= 50 evals)
        (_flat(100, [1.0, 0.2, 1.0, 1.2, 1.0, 1.0, 1.0]), 300, 1.0),
        (_flat(100, [1.0] * 10), 100, 1.0),  # above from the first eval on: a long tail
        (_flat(100, [0.5] * 9 + [1.0]), None, 1.0),  # one eval above, at the budget's edge
        (_flat(100, [0.5] * 5 + [1.0] * 4), None, 1.0),  # a tail of 4: one short of K
        (_flat(100, [1.0] * 5 + [0.5]), None, 0.5),  # fell back at the end: never stable
        (_flat(100, [0.0, 0.5, 0.9]), None, 0.9),  # never reached
        # 60 evals: K = ceil(10% of 60) = 6, so a tail of 5 is short and one of 6 is not
        (_flat(100, [0.5] * 55 + [1.0] * 5), None, (0.5 + 5 * 1.0) / 6),
        (_flat(100, [0.5] * 54 + [1.0] * 6), 100 + 100 * 54, 1.0),
    ],
)
def test_stable_convergence_needs_a_tail_on_hand_made_curves(curve, stable, final):
    run = _run(curve)
    assert run.stable_tail() == max(5, math.ceil(len(curve) / 10))
    assert run.stable_step() == stable
    assert run.to_convergence("stable") == ((stable, False) if stable else (BUDGET, True))
    assert run.final_score() == pytest.approx(final)


def test_final_score_averages_the_last_tenth_of_the_evals():
    run = _run([(10 * i, float(i)) for i in range(1, 21)])  # 20 evals: the last 2
    assert run.final_score() == pytest.approx((19 + 20) / 2)


def _two_cell_design(root, name):
    """study.yaml of cells A and B, each with baseline and c, 5 seeds."""
    cell = {"recipe": "dqn", "strategies": ["baseline", "c"], "seeds": 5, "overrides": []}
    cells = {c: {**cell, "task": c} for c in ("A", "B")}
    OmegaConf.save(OmegaConf.create({"name": name, "cells": cells}), root / "study.yaml")


def _cell_effects_of_a_known_harm(root, seeds: int, cells=("A", "B")):
    """Runs of cells A (c helps in every seed) and B (c hurts in every seed), ``seeds`` each;
    returns ``cell_effects``' per-cell rows (by cell) and comparisons."""
    from chapter_trl.report import cell_effects, final_scores

    _two_cell_design(root, "harm")
    fast, slow = [(200, 1.0), (400, 1.0)], [(200, 0.1), (800, 0.5)]
    helped, hurt = ("c", "baseline"), ("baseline", "c")
    for seed in range(seeds):
        jitter = [(f + seed, v) for f, v in fast]
        for cell in cells:
            quick, late = helped if cell == "A" else hurt
            write_run(root, cell, quick, seed, converged_at=200 + seed, eval_curve=jitter)
            write_run(root, cell, late, seed, converged_at=None, eval_curve=slow)
    design = load_design(root)
    runs, _ = load_runs(root, design)
    scores, randoms = normalised_scores(design, runs)
    table, found = cell_effects(design, runs, scores, final_scores(runs, randoms))
    return {line.split("|")[2].strip(): line.split("|") for line in table.splitlines()[2:]}, found


def test_per_cell_effects_name_the_cell_where_a_technique_hurts(tmp_path):
    """Cell A: c helps in every seed; cell B: c hurts in every seed. The aggregate over both says
    little; the per-cell table says which cell is which, with its exact p: 5 runs above 5 is one
    split of C(10, 5) = 252, two-sided 2 / 252, and the correction over the family of 2 keeps it."""
    rows, found = _cell_effects_of_a_known_harm(tmp_path, seeds=5)
    assert rows["A"][5].strip().startswith("1.00 [1.00, 1.00]")
    assert rows["B"][5].strip().startswith("0.00 [0.00, 0.00]")
    assert rows["B"][6].strip() == f"{2 / 252:.2g} ({2 / 252:.2g})"
    assert {c.name(): c.verdict for c in found} == {
        "C on A (`baseline` -> `c`)": "helps",
        "C on B (`baseline` -> `c`)": "hurts",
    }
    text = write_report(tmp_path, seed_table=None).read_text()
    assert "Where the technique hurts: C on B (`baseline` -> `c`)." in text
    assert "Where the technique helps: C on A (`baseline` -> `c`)." in text
    assert "over the family of 2 of these 2 comparisons" in text
    assert "nominal 95%; with 5 seeds a cell, a percentile" in text


def test_a_harm_from_three_seeds_is_shown_but_not_named(tmp_path):
    """Cell B's harm at 3 seeds a side: the table shows its 0.00 [0.00, 0.00], but the exact
    test's smallest two-sided p for 3 runs against 3 is 2 / 20 = 0.1, so no correction could
    name it; it is shown, outside the family."""
    rows, found = _cell_effects_of_a_known_harm(tmp_path, seeds=3, cells=("B",))
    assert rows["B"][4].strip() == "3" and rows["B"][5].strip().startswith("0.00 [0.00, 0.00]")
    assert rows["B"][6].strip() == "0.1 (-)"
    assert [c.verdict for c in found] == [""]
    text = write_report(tmp_path, seed_table=None).read_text()
    assert "No cell where the technique hurts survives the correction." in text
    assert "family of 0 of these 1 comparisons" in text


def test_a_harm_the_final_score_does_not_share_is_not_named(tmp_path):
    """Slower early, no worse at the end: c's runs in B reach the threshold late, so their area
    is below baseline's in every seed (q < 0.05), but their final score is the same: the rule
    asks the final score to move the same way, and it does not name the harm."""
    from chapter_trl.report import cell_effects, final_scores

    _two_cell_design(tmp_path, "late")
    for seed in range(5):
        early = [(200 + seed, 1.0), (800, 1.0)]
        write_run(tmp_path, "B", "baseline", seed, converged_at=200 + seed, eval_curve=early)
        write_run(tmp_path, "B", "c", seed, converged_at=800, eval_curve=[(200, 0.1), (800, 1.0)])
    design = load_design(tmp_path)
    runs, _ = load_runs(tmp_path, design)
    scores, randoms = normalised_scores(design, runs)
    _, found = cell_effects(design, runs, scores, final_scores(runs, randoms))
    assert found[0].q["score"] < 0.05 and found[0].effects[1][0] == 0.5
    assert found[0].verdict == ""


def test_a_cell_whose_warm_up_ends_no_episode_says_why_it_is_not_scored(tmp_path):
    """MountainCarContinuous's 112-frame warm-up ends none of its 999-step episodes: the report
    says the cell is unscored for that reason, not that it has no run (cell B has none)."""
    _two_cell_design(tmp_path, "unscored")
    for seed in range(2):
        folder = write_run(tmp_path, "A", "baseline", seed, converged_at=200, eval_curve=[(200, 1)])
        (folder / "logs/scalars/train/episode_length.csv").write_text("1,500\n")  # > WARMUP
    text = write_report(tmp_path, seed_table=None).read_text()
    assert "A (none: no episode ended in the warm-up, so the cell is not scored; " in text
    assert "B (no run yet)" in text


def test_a_cell_whose_warm_up_ends_no_episode_is_scored_from_its_measured_random_policy(tmp_path):
    """``random_policy.json`` (``python -m chapter_trl.report.random_policy``) gives cell A, whose
    warm-ups end no episode, its 0; cell B keeps its warm-up episodes' mean (0.0 in
    ``write_run``) although the file has an entry for it too."""
    _two_cell_design(tmp_path, "measured")
    for cell in "AB":
        for seed in range(2):
            folder = write_run(
                tmp_path, cell, "baseline", seed, converged_at=200, eval_curve=[(200, 1.0)]
            )
            if cell == "A":
                (folder / "logs/scalars/train/episode_length.csv").write_text("1,500\n")
    entry = {"episodes": 3, "mean_return": -3.0, "command": "python -m ... --cell A"}
    (tmp_path / "random_policy.json").write_text(json.dumps({"A": entry, "B": entry, "Z": entry}))
    design = load_design(tmp_path)
    assert sorted(design.random_policy) == ["A", "B"]  # Z is no cell of the study
    runs, _ = load_runs(tmp_path, design)
    scores, randoms = normalised_scores(design, runs)
    assert randoms == {"A": -3.0, "B": 0.0}
    # the curve: the random score until the eval at 200 of the 1,000-frame budget, then 1.0
    grid = np.linspace(0, BUDGET, 201)
    expected_a = np.mean(np.where(grid < 200, 0.0, 1.0))
    assert scores[("A", "baseline", 0)] == pytest.approx(expected_a)
    text = write_report(tmp_path, seed_table=None).read_text()
    assert (
        "A -3.0 (no episode ended in the warm-up: the mean of 3 whole episodes of the uniform "
        "random policy, `python -m ... --cell A`)" in text
    )
    assert "B 0.0," in text or "B 0.0." in text


def test_a_report_over_several_studies_aggregates_each_and_shows_a_sweep_apart(tmp_path):
    """``main`` (cells A, B; 5 seeds), ``extra`` (cell D; 3 seeds, as study=paper_continuous
    beside study=paper) and a capacity sweep (E at two capacities) in one report: Table 1 and the
    aggregates are over A, B and D, per study and together, each cell with all its seeds;
    the sweep's cells get their buffer-size section and per-cell rows, not Table 1 columns."""
    main, extra, sweep = (tmp_path / name for name in ("main", "extra", "sweep"))
    for root in (main, extra, sweep):
        root.mkdir()
    _two_cell_design(main, "main")
    cell = {"recipe": "dqn", "strategies": ["baseline", "c"], "overrides": []}
    OmegaConf.save(
        OmegaConf.create({"name": "extra", "cells": {"D": {**cell, "task": "D", "seeds": 3}}}),
        extra / "study.yaml",
    )
    caps = {
        f"E-cap{c}": {**cell, "task": "E", "seeds": 3, "overrides": [f"replay.capacity={c}"]}
        for c in (10, 100)
    }
    OmegaConf.save(OmegaConf.create({"name": "sweep", "cells": caps}), sweep / "study.yaml")
    fast, slow = [(200, 1.0), (400, 1.0)], [(200, 0.1), (800, 1.0)]
    for root, cells, seeds in ((main, "AB", 5), (extra, ["D"], 3), (sweep, list(caps), 3)):
        for cell_name in cells:
            for seed in range(seeds):
                jitter = [(f + seed, v) for f, v in fast]
                write_run(root, cell_name, "c", seed, converged_at=200 + seed, eval_curve=jitter)
                write_run(root, cell_name, "baseline", seed, converged_at=800, eval_curve=slow)

    from chapter_trl.report import main as report_cli

    report_cli([str(main), "--no-seed-table", "--with", str(extra), "--with", str(sweep)])
    text = (main / "report.md").read_text()
    assert text.startswith("# Study `main` with `extra` with `sweep`")
    assert f"--with {extra} --with {sweep}`" in text
    assert "`python -m chapter_trl study study=extra`" in text
    assert text.count("| strategy | A | B | D |") == 3  # episodes, steps, stable steps
    groups = {}
    for block in text.split("### Over matched cells: ")[1:]:
        title, body = block.split("\n", 1)
        groups[title] = next(line for line in body.splitlines() if line.startswith("| C |"))
    assert groups["study `main`"].startswith("| C | 2 | 5 | 1.00")
    assert groups["study `extra`"].startswith("| C | 1 | 3 | 1.00")
    assert groups["studies `main`, `extra` together"].startswith("| C | 3 | 3-5 | 1.00")
    assert "study `sweep`" not in groups  # a sweep is not aggregated
    # the bootstrap's caveat names the seeds a cell the designs give (5 and 3)
    assert "nominal 95%; with 3-5 seeds a cell, a percentile" in text
    assert "| C | E-cap10 | `baseline` -> `c` | 3 |" in text
    assert "## Buffer size" in text and "capacity 100" in text
    assert "### IQM of the normalised score: all cells, strategies without H, study `extra`" in text

    clash = tmp_path / "clash"
    clash.mkdir()
    _two_cell_design(clash, "clash")
    with pytest.raises(ValueError, match="cell 'A' is in both study 'main' and study 'clash'"):
        write_report(main, seed_table=None, also=(clash,))


def test_the_aggregate_uses_every_seed_of_a_cell_that_has_more(tmp_path):
    """Cell A has 10 seeds, B 5. In A, c learns fast on seeds 5-9 and like the baseline on 0-4
    (ties): P(c > baseline) = (50 + 50 / 2) / 100 = 0.75 over all 10 seeds, 0.5 over the first 5;
    in B, c is slower on every seed (0). The aggregate is their mean, 0.375 (0.25 if it cut A to
    5 seeds), and the steps ratio the geometric mean over cells of each cell's own."""
    cell = {"recipe": "dqn", "strategies": ["baseline", "c"], "overrides": []}
    cells = {"A": {**cell, "task": "A", "seeds": 10}, "B": {**cell, "task": "B", "seeds": 5}}
    OmegaConf.save(OmegaConf.create({"name": "ragged", "cells": cells}), tmp_path / "study.yaml")
    fast, slow = [(200, 1.0), (400, 1.0)], [(200, 0.1), (800, 1.0)]
    for seed in range(10):
        c_fast = seed >= 5
        write_run(tmp_path, "A", "baseline", seed, converged_at=800, eval_curve=slow)
        write_run(
            tmp_path,
            "A",
            "c",
            seed,
            converged_at=200 if c_fast else 800,
            eval_curve=fast if c_fast else slow,
        )
    for seed in range(5):
        write_run(tmp_path, "B", "baseline", seed, converged_at=200, eval_curve=fast)
        write_run(tmp_path, "B", "c", seed, converged_at=400, eval_curve=slow)
    design = load_design(tmp_path)
    runs, _ = load_runs(tmp_path, design)
    scores, randoms = normalised_scores(design, runs)
    from chapter_trl.report import final_scores

    row = technique_effects(design, runs, scores, final_scores(runs, randoms)).splitlines()[2]
    cols = [c.strip() for c in row.split("|")[1:-1]]
    assert cols[:3] == ["C", "2", "5-10"]
    assert cols[3].startswith("0.38 [")  # 0.375 (round half to even would print 0.38 too)
    # steps: A, mean log(c) - mean log(baseline) = log(200 / 800) / 2; B, log(400 / 200)
    ratio = math.exp((math.log(200 / 800) / 2 + math.log(400 / 200)) / 2)
    assert cols[5].startswith(f"{ratio:.2f} [")


def test_the_ragged_statistics_are_rliables_where_the_counts_are_equal():
    from rliable import metrics

    from chapter_trl.report import ragged_improvement, ragged_interval, ragged_log_ratio

    rng = np.random.default_rng(3)
    x, y = rng.normal(size=(6, 4)), rng.normal(size=(6, 4)).round(1)  # seeds x cells, some ties
    cells = [(x[:, m][None], y[:, m][None]) for m in range(4)]
    assert ragged_improvement(cells)[0] == pytest.approx(
        float(metrics.probability_of_improvement(x, y)), abs=1e-12
    )
    a, b = np.exp(x), np.exp(y)
    steps = [(a[:, m][None], b[:, m][None]) for m in range(4)]
    assert ragged_log_ratio(steps)[0] == pytest.approx(math.exp(np.mean(np.log(a / b))))
    point, lo, hi = ragged_interval([(x[:, m], y[:, m]) for m in range(4)], ragged_improvement)
    assert lo <= point <= hi and 0 <= lo < hi <= 1


def test_resolution_table_flags_a_coarse_eval_grid_and_tests_strategies_differ(tmp_path):
    """Cell A's evals every 400 steps against convergence spread over 100-900: coarse; its two
    strategies converge apart (Kruskal-Wallis p small). Cell B: fine grid, strategies alike."""
    from chapter_trl.report import resolution_table

    _two_cell_design(tmp_path, "res")
    for seed in range(5):
        for strategy, at in (("baseline", 100 + 10 * seed), ("c", 800 + 10 * seed)):
            coarse = [(400, 0.5 if strategy == "c" else 1.0), (800, 1.0)]
            write_run(tmp_path, "A", strategy, seed, converged_at=at, eval_curve=coarse)
            fine = [(f, 1.0) for f in range(10, 1000, 10)]
            write_run(tmp_path, "B", strategy, seed, converged_at=100 + 100 * seed, eval_curve=fine)
    design = load_design(tmp_path)
    runs, _ = load_runs(tmp_path, design)
    scores, _ = normalised_scores(design, runs)
    rows = {
        r.split("|")[1].strip(): [c.strip() for c in r.split("|")[2:-1]]
        for r in resolution_table(design, runs, scores).splitlines()[2:]
    }
    assert rows["A"][1] == "400" and rows["A"][3].endswith("(coarse)")
    assert float(rows["A"][5]) < 0.05  # steps: 100-140 against 800-840
    assert rows["B"][1] == "10" and "coarse" not in rows["B"][3]
    assert float(rows["B"][5]) > 0.5  # the same steps for both strategies


def test_the_report_folder_keeps_only_the_figures_it_shows(study):
    stale = study / "figures" / "curves_Gone-v0.png"
    stale.parent.mkdir(exist_ok=True)
    stale.write_bytes(b"an earlier report's figure")
    write_report(study)
    assert not stale.exists() and (study / "figures" / "curves_A.png").exists()


def test_the_report_is_the_same_every_time_it_is_made(study):
    """rliable's bootstraps draw from numpy's global RNG whatever random_state they get: the
    report seeds it for each (two reports after different global draws are equal)."""
    import numpy as np

    np.random.seed(1)
    first = write_report(study).read_text()
    np.random.seed(2)
    np.random.rand(7)
    assert write_report(study).read_text() == first


def test_an_aggregate_no_cell_can_fill_says_so_and_one_short_of_seeds_waits(tmp_path):
    """The IQM over the 4 strategies without H: a design whose cells run only baseline and c
    (a capacity sweep's) can never fill it and says so; a cell that runs all 4 with one seed
    each waits for more runs."""
    from chapter_trl.report.sections.aggregate import aggregate

    four = ["baseline", "c", "p", "cp"]
    for name, strategies in (("pairs", ["baseline", "c"]), ("four", four)):
        root = tmp_path / name
        root.mkdir()
        cell = {"recipe": "dqn", "task": "A", "strategies": strategies, "seeds": 3}
        OmegaConf.save(
            OmegaConf.create({"name": name, "cells": {"A": {**cell, "overrides": []}}}),
            root / "study.yaml",
        )
        for strategy in strategies:
            write_run(root, "A", strategy, 0, converged_at=200, eval_curve=[(200, 1.0)])
        design = load_design(root)
        runs, _ = load_runs(root, design)
        scores, _ = normalised_scores(design, runs)
        text = aggregate(design, runs, scores, root)
        section = text.split("strategies without H")[1]
        if name == "pairs":
            expected = "Cells: none (no cell of the study runs all of `baseline`, `c`, `p`, `cp`)."
            assert expected in section
            assert "Not enough runs yet" not in text
        else:
            assert "Cells: A." in section and "Not enough runs yet" in section


def _record_cpu(
    folder: Path, model: str, isa: list[str], dispatch: str = "AVX2", blas: str | None = "mkl"
) -> None:
    path = folder / "summary.json"
    summary = json.loads(path.read_text())
    summary["cpu"] = {"model": model, "isa": isa, "torch_capability": dispatch}
    if blas:  # summaries from before the BLAS was recorded have no "blas"
        summary["cpu"]["blas"] = blas
    path.write_text(json.dumps(summary))


def test_the_report_counts_each_cells_runs_per_cpu_kind(study):
    """Cell A's three baseline seeds ran on two CPU kinds and its c seeds recorded none (runs
    from before the summary had ``cpu``): the table counts each, and lists each kind's ISA."""
    folders = {f.name[: -len("-000000000000")]: f for f in (study / "runs").iterdir()}
    _record_cpu(folders["A-baseline-s0"], "Intel Xeon", ["avx2", "amx_tile"])
    _record_cpu(folders["A-baseline-s1"], "Intel Xeon", ["avx2", "amx_tile"])
    _record_cpu(folders["A-baseline-s2"], "AMD EPYC", ["avx2"])
    for strategy in ("baseline", "c", "h", "ch"):
        for seed in range(3 if strategy != "ch" else 2):
            _record_cpu(folders[f"B-goal-{strategy}-s{seed}"], "AMD EPYC", ["avx2"])
    text = write_report(study).read_text()
    section = text.split("## Machines")[1].split("## Missing")[0]
    rows = {
        line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
        for line in section.splitlines()
        if line.startswith("| ") and not line.startswith(("| cell", "| ---"))
    }
    assert "| cell | Intel Xeon | AMD EPYC | not recorded |" in section
    assert rows == {"A": ["2", "1", "3"], "B-goal": ["0", "11", "0"]}
    assert "- Intel Xeon: ISA avx2, amx_tile; torch dispatch AVX2; BLAS mkl." in section
    assert "- AMD EPYC: ISA avx2; torch dispatch AVX2; BLAS mkl." in section


def test_two_cpus_of_one_name_but_other_arithmetic_are_two_kinds(study):
    """The name "AMD EPYC" covers a Zen 2 (AVX2) and a Zen 5 (AVX-512, torch dispatching
    AVX512): a run reproduces on one of them only, so the table counts them apart and names each
    by the fields that differ; a model with one kind keeps its bare name. A run that did not
    record its BLAS is not a third kind."""
    folders = {f.name[: -len("-000000000000")]: f for f in (study / "runs").iterdir()}
    _record_cpu(folders["A-baseline-s0"], "AMD EPYC", ["avx2"])
    _record_cpu(folders["A-baseline-s1"], "AMD EPYC", ["avx2", "avx512f"], "AVX512")
    _record_cpu(folders["A-baseline-s2"], "AMD EPYC", ["avx2", "avx512f"], "AVX512")
    _record_cpu(folders["A-c-s0"], "Intel Xeon", ["avx2", "avx512f"], "AVX512")
    _record_cpu(folders["A-c-s1"], "AMD EPYC", ["avx2"], blas=None)
    section = write_report(study).read_text().split("## Machines")[1].split("## Missing")[0]
    header = "| cell | AMD EPYC (avx2; AVX2) | AMD EPYC (avx2, avx512f; AVX512) | Intel Xeon |"
    assert header + " not recorded |" in section
    assert "| A | 2 | 2 | 1 | 1 |" in section
    zen5 = "- AMD EPYC (avx2, avx512f; AVX512): ISA avx2, avx512f; torch dispatch AVX512;"
    assert zen5 in section


@pytest.fixture(autouse=True)
def _fewer_bootstrap_draws(monkeypatch):
    """The report's bootstraps at 200 draws (2,000 in a real report): the tests check what the
    report shows and how it is computed, not the third digit of an interval."""
    from chapter_trl.report import stats

    monkeypatch.setattr(stats, "BOOTSTRAP_REPS", 200)


@pytest.mark.parametrize("kind", ["continuous", "ties", "identical", "one_run"])
def test_probability_of_improvement_is_rliables_bit_for_bit(kind):
    """The report's P(X > Y) (pairs counted at once) against rliable's (scipy's Mann-Whitney U
    per task), on scores with and without ties, identical columns and single runs."""
    from rliable import metrics

    from chapter_trl.report.stats import probability_of_improvement

    rng = np.random.default_rng(7)
    for _ in range(200):
        nx, ny, tasks = (1, 1, 3) if kind == "one_run" else (*rng.integers(2, 11, 2), 5)
        x = rng.normal(size=(nx, tasks))
        y = rng.normal(size=(ny, tasks))
        if kind == "ties":
            x, y = rng.integers(0, 3, x.shape) / 2, rng.integers(0, 3, y.shape) / 2
        if kind == "identical":
            y = x.copy()
        ours, theirs = probability_of_improvement(x, y), metrics.probability_of_improvement(x, y)
        assert ours == theirs and type(ours) is type(theirs)
    assert probability_of_improvement(np.ones((3, 1)), np.zeros((2, 1))) == 1.0
    assert probability_of_improvement(np.zeros((3, 1)), np.zeros((2, 1))) == 0.5


@pytest.mark.parametrize("shape", [(5, 1), (10, 3), (3, 24)])
def test_bootstrap_intervals_are_rliables_bit_for_bit(shape):
    """The report's bootstrap (``stats.stratified_bootstrap``, drawn in one call and evaluated
    over all draws at once) gives rliable's ``get_interval_estimates`` exactly, for each
    statistic the report bootstraps, ties included; and its performance profiles rliable's
    ``create_performance_profile``."""
    from rliable import library as rly
    from rliable import metrics

    from chapter_trl.report import stats

    rng = np.random.default_rng(shape[0] * shape[1])
    x, y = rng.random(shape) + 0.1, rng.random(shape) + 0.1
    x[0, 0] = y[1, 0]  # a tie
    cases = [
        ((x, y), stats.probability_of_improvement, stats.improvement_over_draws),
        ((x, y), stats.log_ratio, stats.log_ratio_over_draws),
        ((x, y), stats.probability_of_improvement, None),  # the loop, for unequal shapes
        (x, metrics.aggregate_iqm, stats.iqm_over_draws),
    ]
    for scores, func, over_draws in cases:
        ours = stats.bootstrap_interval(scores, func, over_draws)
        with stats.rliable_draws():
            point, ci = rly.get_interval_estimates(
                {"x": scores},
                lambda *m, f=func: np.array([f(*m)]),
                reps=stats.BOOTSTRAP_REPS,
                random_state=np.random.RandomState(0),
            )
        assert ours == (float(np.ravel(point["x"])[0]), *map(float, np.ravel(ci["x"])))
    taus = np.linspace(-0.25, 1.25, 61)
    profiles, cis = stats.performance_profiles({"a": x, "b": y}, taus)
    with stats.rliable_draws():
        theirs, their_cis = rly.create_performance_profile(
            {"a": x, "b": y}, taus, reps=stats.BOOTSTRAP_REPS
        )
    for key in ("a", "b"):
        assert np.array_equal(profiles[key], theirs[key])
        assert np.array_equal(cis[key], their_cis[key])


def test_a_task_without_a_solved_score_is_scored_up_to_its_best_run(tmp_path):
    """MinAtar's and Atari's tasks have no threshold: 1 on the normalised scale is the best eval
    any of the cell's runs reached, and no run counts as stably converged."""
    from chapter_trl.report.stats import score_top

    study = tmp_path / "study"
    study.mkdir()
    (study / "study.yaml").write_text(
        "name: s\nseeds: 1\ncells:\n  G: {recipe: dqn, task: G, strategies: [baseline, p], "
        "seeds: 1}\n"
    )
    write_run(study, "G", "baseline", 0, converged_at=None, threshold=None,
              eval_curve=[(500, 2.0), (1000, 4.0)])  # fmt: skip
    write_run(study, "G", "p", 0, converged_at=None, threshold=None,
              eval_curve=[(500, 4.0), (1000, 8.0)])  # fmt: skip
    design = load_design(study)
    runs, _ = load_runs(study, design)
    assert score_top([runs[("G", "baseline", 0)], runs[("G", "p", 0)]]) == 8.0
    scores, randoms = normalised_scores(design, runs)
    grid = np.linspace(0, BUDGET, 201)
    p_curve = np.select([grid >= 1000, grid >= 500], [8.0, 4.0], randoms["G"])
    expected = ((p_curve - randoms["G"]) / (8.0 - randoms["G"])).mean()
    assert scores[("G", "p", 0)] == pytest.approx(expected)
    assert runs[("G", "p", 0)].stable_step() is None
