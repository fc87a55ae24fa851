"""``python -m chapter_trl.report <study folder>``: ``report.md`` and its figures, from run folders.

Everything in the report is read from what the study wrote: ``study.yaml`` (the cells it expects)
and each run folder's ``config.yaml``, ``summary.json`` and logged scalars. Nothing is re-run, so
a study still under way reports what has finished and lists the rest as missing.

Statistics (seeds are few, so each figure says how it was made):
- steps and episodes to convergence: median over seeds with the order-statistic interval for the
  median and its exact coverage from the binomial (``median_interval``): the narrowest such
  interval that reaches 95%, or, with 5 seeds or fewer, [min, max] at its own level (93.8% for 5
  seeds, 87.5% for 4). A run that did not converge counts at its budget (frames, or the episodes
  it ran) and the cell is marked.
- normalised score of a run: the area under its eval curve over the budget (the last eval so far
  at each of 201 points from 0 to the budget, the random policy's score before the first eval),
  scaled so that 0 is the random policy and 1 the task's threshold. It rewards learning fast and
  staying there. The random policy's score is the mean return of the training episodes that ended
  within the uniform-random warm-up (pooled over the cell's runs); 0 on success-rate tasks.
- per technique (C, P, H): rliable's probability of improvement of "with" over "without" on
  matched cells (same task, same other letters, same seeds), and the geometric mean ratio of
  steps to convergence, each with a stratified-bootstrap 95% CI.
- across tasks: rliable's IQM of the normalised score with stratified-bootstrap CIs, and
  performance profiles.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from chapter_trl.plotting import pyplot
from chapter_trl.runlog import atomic_write_text
from chapter_trl.strategies import STRATEGIES, parse_strategy

CI_LEVEL = 0.95
BOOTSTRAP_REPS = 2000
MARK = "†"  # the cell holds a run that did not converge, counted at its budget
SEED_TABLE = Path(__file__).with_name("reference") / "seed_table1.csv"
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
FINAL_FRACTION = 0.1  # the final score: the mean of the last 10% of a run's evals


@dataclass
class Run:
    """One finished run of a study, as its folder records it."""

    cell: str
    strategy: str
    seed: int
    folder: Path
    summary: dict
    budget: int  # total_frames
    warmup: int  # init_random_frames: uniform random actions
    eval_frames: np.ndarray
    eval_scores: np.ndarray
    random_returns: list[float]

    def to_convergence(self, unit: str) -> tuple[float, bool]:
        """(steps or episodes to convergence, censored?): at the budget when it never converged.
        ``stable``: env steps of the first eval from which every later eval of the run is at the
        threshold or above (the seed paper's first crossing, ``steps``, counts a lucky eval)."""
        s = self.summary
        if unit == "stable":
            step = self.stable_step()
            return (float(self.budget), True) if step is None else (float(step), False)
        if s["converged"]:
            return float(
                s["steps_to_convergence" if unit == "steps" else "episodes_to_convergence"]
            ), False
        return float(self.budget if unit == "steps" else s["episodes"]), True

    def stable_step(self) -> float | None:
        """Env steps at the first eval after which the eval score never falls below the
        threshold again (None when the last eval is below it)."""
        below = np.flatnonzero(self.eval_scores < self.summary["threshold"])
        first = 0 if not len(below) else below[-1] + 1
        return None if first >= len(self.eval_scores) else float(self.eval_frames[first])

    def final_score(self) -> float:
        """The mean of the last ``FINAL_FRACTION`` of the evals (at least one); NaN without."""
        if not len(self.eval_scores):
            return float("nan")
        k = max(1, math.ceil(FINAL_FRACTION * len(self.eval_scores)))
        return float(np.mean(self.eval_scores[-k:]))


@dataclass
class Design:
    name: str
    cells: dict[str, dict]  # name -> recipe, task, strategies, seeds, overrides

    def applies(self, cell: str, strategy: str) -> bool:
        return strategy in self.cells[cell]["strategies"]


@dataclass
class CellStat:
    median: float
    lo: float
    hi: float
    converged: int
    n: int
    coverage: float  # of [lo, hi] for the median, exact (``median_interval``)

    @property
    def censored(self) -> bool:
        return self.converged < self.n


# ---------------------------------------------------------------------------- reading the folders


def read_scalar(folder: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of one logged scalar (TorchRL's CSVLogger: ``step,value`` lines)."""
    path = folder / "logs" / "scalars" / f"{name}.csv"
    if not path.exists():
        return np.zeros(0), np.zeros(0)
    rows = [r for r in csv.reader(path.open()) if len(r) == 2]
    data = np.array([[float(a), float(b)] for a, b in rows]).reshape(-1, 2)
    return data[:, 0], data[:, 1]


def load_design(study_dir: Path) -> Design:
    path = study_dir / "study.yaml"
    if not path.exists():
        raise FileNotFoundError(
            f"{path} is missing: is {study_dir} a study folder (recipes/study.py)?"
        )
    raw = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    return Design(raw["name"], raw["cells"])


def parse_folder_name(name: str, design: Design) -> tuple[str, str, int] | None:
    """``<cell>-<strategy>-s<seed>-<hash>`` -> (cell, strategy, seed); None if not one of ours."""
    for cell in sorted(design.cells, key=len, reverse=True):
        if not name.startswith(cell + "-"):
            continue
        parts = name[len(cell) + 1 :].split("-")
        if len(parts) == 3 and parts[1][:1] == "s" and parts[1][1:].isdigit():
            return cell, parts[0], int(parts[1][1:])
    return None


def load_run(folder: Path, cell: str, strategy: str, seed: int) -> Run:
    summary = json.loads((folder / "summary.json").read_text())
    cfg = OmegaConf.load(folder / "config.yaml")
    metric = "success_rate" if summary["metric"] == "success" else "mean_return"
    # the i-th eval's frames and score: both are logged by one call, a row each (paired by
    # order, not by step: with eval.every_frames two evals can share an episode count)
    _, frames = read_scalar(folder, "eval/frames")
    _, scores = read_scalar(folder, f"eval/{metric}")
    n = min(len(frames), len(scores))
    _, lengths = read_scalar(folder, "train/episode_length")
    _, returns = read_scalar(folder, "train/episode_return")
    warmup = int(cfg.collector.init_random_frames)
    ended = np.cumsum(lengths) if len(lengths) else np.zeros(0)
    random_returns = returns[: len(ended)][ended <= warmup].tolist() if len(returns) else []
    return Run(
        cell=cell,
        strategy=strategy,
        seed=seed,
        folder=folder,
        summary=summary,
        budget=int(cfg.total_frames),
        warmup=warmup,
        eval_frames=frames[:n],
        eval_scores=scores[:n],
        random_returns=random_returns,
    )


def load_runs(study_dir: Path, design: Design) -> tuple[dict[tuple[str, str, int], Run], list[str]]:
    """The finished runs by (cell, strategy, seed), and notes on the folders that were not used."""
    runs: dict[tuple[str, str, int], Run] = {}
    notes = []
    for folder in sorted(p for p in (study_dir / "runs").glob("*") if p.is_dir()):  # no locks
        key = parse_folder_name(folder.name, design)
        if key is None:
            notes.append(f"`{folder.name}`: not a run of this study's cells, ignored")
            continue
        summary = folder / "summary.json"
        if not summary.exists() or json.loads(summary.read_text()).get("stopped_early"):
            notes.append(f"`{folder.name}`: not finished (in progress or interrupted)")
            continue
        if key in runs:  # the same job under another config hash: keep the newest
            older, newer = sorted(
                [runs[key].folder, folder], key=lambda f: (f / "summary.json").stat().st_mtime
            )
            notes.append(f"`{older.name}`: an older run of the same job (config changed), ignored")
            if newer != folder:
                continue
        runs[key] = load_run(folder, *key)
    return runs, notes


# ---------------------------------------------------------------------------- statistics


def median_interval(values, level: float = CI_LEVEL) -> tuple[float, float, float, float]:
    """(median, lower, upper, coverage): the distribution-free interval for the median of the
    population the seeds come from, [x(k), x(n+1-k)] of the sorted values, and its exact coverage
    P(k <= B <= n-k) = 1 - 2 P(B < k), B ~ Binomial(n, 1/2) (for a continuous distribution; with
    ties, as on an eval grid, at least that). k is the largest with coverage >= ``level``; where
    even [min, max] (k = 1) falls short of it, as for n <= 5 at 95% (n = 4: 87.5%, n = 5: 93.8%),
    that interval is returned with its own, lower, coverage: never a level it does not reach."""
    x = np.sort(np.asarray(values, dtype=float))
    n = len(x)

    def coverage(k: int) -> float:
        return 1 - 2 * sum(math.comb(n, j) for j in range(k)) / 2**n

    k = 1
    while k + 1 <= (n + 1) // 2 and coverage(k + 1) >= level:
        k += 1
    return float(np.median(x)), float(x[k - 1]), float(x[n - k]), coverage(k)


def cell_stats(design: Design, runs, unit: str) -> dict[str, dict[str, CellStat | None]]:
    """{strategy: {cell: CellStat, or None where the strategy applies but nothing finished}};
    a strategy that does not apply to a cell has no entry for it (N/A)."""
    table: dict[str, dict[str, CellStat | None]] = {}
    for strategy in STRATEGIES:
        row = {}
        for cell in design.cells:
            if not design.applies(cell, strategy):
                continue
            found = [r for (c, s, _), r in sorted(runs.items()) if c == cell and s == strategy]
            if not found:
                row[cell] = None
                continue
            values = [r.to_convergence(unit) for r in found]
            median, lo, hi, coverage = median_interval([v for v, _ in values])
            converged = sum(not censored for _, censored in values)
            row[cell] = CellStat(median, lo, hi, converged, len(found), coverage)
        table[strategy] = row
    return table


def random_score(cell_runs: list[Run]) -> float | None:
    if cell_runs and cell_runs[0].summary["metric"] == "success":
        return 0.0
    pooled = [x for r in cell_runs for x in r.random_returns]
    return float(np.mean(pooled)) if pooled else None


def normalised_auc(run: Run, random: float, points: int = 201) -> float:
    """Mean over the budget of the last eval so far, 0 = ``random``, 1 = the threshold."""
    threshold = run.summary["threshold"]
    curve = _curve(run, np.linspace(0, run.budget, points))
    curve = np.where(np.isnan(curve), random, curve)
    return float(np.mean((curve - random) / (threshold - random)))


def normalised_scores(design: Design, runs) -> tuple[dict, dict[str, float | None]]:
    randoms = {
        cell: random_score([r for (c, _, _), r in runs.items() if c == cell])
        for cell in design.cells
    }
    scores = {
        key: normalised_auc(run, randoms[key[0]])
        for key, run in runs.items()
        if randoms[key[0]] is not None
    }
    return scores, randoms


def final_scores(runs, randoms: dict[str, float | None]) -> dict:
    """Each run's final score (``Run.final_score``) on the normalised scale: 0 the random
    policy, 1 the threshold."""
    out = {}
    for key, run in runs.items():
        random = randoms[key[0]]
        if random is not None:
            out[key] = (run.final_score() - random) / (run.summary["threshold"] - random)
    return out


# ---------------------------------------------------------------------------- the report's parts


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


def read_seed_table(path: Path = SEED_TABLE) -> dict[str, dict[str, str]]:
    """{our strategy: {seed column: the number as printed}} from the seed paper's Table 1."""
    lines = [line for line in path.read_text().splitlines() if line and not line.startswith("#")]
    out = {}
    for row in csv.DictReader(lines):
        letters = parse_strategy(row.pop("strategy"))
        name = next(s for s in STRATEGIES if parse_strategy(s) == letters)
        out[name] = row
    return out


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


def _thousands(x: float, _pos=None) -> str:
    """Tick label for env steps: 20000 -> "20k", 1500000 -> "1.5M"."""
    if abs(x) >= 1e6:
        return f"{x / 1e6:g}M"
    return f"{x / 1000:g}k" if x else "0"


def _curve(run: Run, grid: np.ndarray) -> np.ndarray:
    """The last eval so far at each grid point (NaN before the first eval)."""
    idx = np.searchsorted(run.eval_frames, grid, side="right") - 1
    out = np.full(len(grid), np.nan)
    ok = idx >= 0
    out[ok] = run.eval_scores[idx[ok]]
    return out


def plot_curves(design: Design, runs, fig_dir: Path) -> list[tuple[str, Path]]:
    """Per cell: eval score against env steps, mean and a band of one std across seeds, one
    panel a strategy plus an overlay of all."""
    plt = pyplot()

    out = []
    for cell, spec in design.cells.items():
        cell_runs = {
            s: [r for (c, s2, _), r in sorted(runs.items()) if c == cell and s2 == s]
            for s in spec["strategies"]
        }
        if not any(cell_runs.values()):
            continue
        budget = max(r.budget for rs in cell_runs.values() for r in rs)
        grid = np.linspace(0, budget, 201)
        n = len(spec["strategies"]) + 1
        cols = min(n, 5)
        rows = math.ceil(n / cols)
        fig, axes = plt.subplots(
            rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False, sharex=True, sharey=True
        )
        overlay = axes.flat[0]
        any_run = next(r for rs in cell_runs.values() for r in rs)
        ylabel = "eval success rate" if any_run.summary["metric"] == "success" else "eval return"
        for i, (strategy, rs) in enumerate(cell_runs.items()):
            ax = axes.flat[i + 1]
            ax.set_title(f"{strategy} ({len(rs)} seeds)", fontsize=9)
            if not rs:
                continue
            curves = np.array([_curve(r, grid) for r in rs])
            with warnings.catch_warnings():  # grid points before any seed's first eval: NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                mean, std = np.nanmean(curves, axis=0), np.nanstd(curves, axis=0)
            color = f"C{i}"
            for ax_ in (ax, overlay):
                ax_.plot(grid, mean, color=color, lw=1.2, label=strategy)
                ax_.fill_between(grid, mean - std, mean + std, color=color, alpha=0.2, lw=0)
            ax.axhline(any_run.summary["threshold"], color="k", ls="--", lw=0.7)
        overlay.axhline(any_run.summary["threshold"], color="k", ls="--", lw=0.7)
        overlay.set_title("all strategies", fontsize=9)
        overlay.legend(fontsize=7, loc="best")
        for ax in axes.flat[n:]:
            ax.axis("off")
        for ax in axes.flat:  # 100000 next to 80000 runs together in a 3-inch panel
            ax.xaxis.set_major_formatter(_thousands)
        for ax in axes[-1]:
            ax.set_xlabel("env steps", fontsize=8)
        for ax in axes[:, 0]:
            ax.set_ylabel(ylabel, fontsize=8)
        fig.suptitle(f"{cell}: mean over seeds, band = 1 std", fontsize=10)
        fig.tight_layout()
        path = fig_dir / f"curves_{cell}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        out.append((cell, path))
    return out


def plot_weight_diagnostics(design: Design, runs, fig_dir: Path) -> list[tuple[str, Path]]:
    """Per cell with P runs: the sampled batches' mean and smallest PER importance weight
    (``train/is_weight_mean``, ``train/is_weight_min``) against env steps, the median over seeds,
    log scale, so a collapse of the weights (and with them of the update) is seen at once."""
    plt = pyplot()

    out = []
    for cell, spec in design.cells.items():
        logged = {}
        for strategy in spec["strategies"]:
            if "p" not in parse_strategy(strategy):
                continue
            rs = [r for (c, s, _), r in sorted(runs.items()) if c == cell and s == strategy]
            series = [
                (
                    read_scalar(r.folder, "train/is_weight_mean"),
                    read_scalar(r.folder, "train/is_weight_min"),
                )
                for r in rs
            ]
            series = [(m, lo) for m, lo in series if len(m[0])]
            if series:
                logged[strategy] = series
        if not logged:
            continue
        fig, axes = plt.subplots(1, 2, figsize=(8, 3), sharex=True, sharey=True)
        for i, (strategy, series) in enumerate(logged.items()):
            for ax, which in zip(axes, (0, 1)):
                steps = series[0][which][0]
                n = min(len(x[which][0]) for x in series)
                values = np.median(np.array([x[which][1][:n] for x in series]), axis=0)
                ax.plot(steps[:n], values, color=f"C{i}", lw=1, label=f"{strategy} ({len(series)})")
        for ax, title in zip(axes, ("mean weight of the batch", "smallest weight of the batch")):
            ax.set_yscale("log")
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("env steps", fontsize=8)
            ax.xaxis.set_major_formatter(_thousands)
        axes[0].set_ylabel("PER importance weight", fontsize=8)
        axes[0].legend(fontsize=7, loc="best")
        fig.suptitle(f"{cell}: importance weights, median over seeds", fontsize=10)
        fig.tight_layout()
        path = fig_dir / f"weights_{cell}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        out.append((cell, path))
    return out


def _common_seeds(keys: list[tuple[str, str]], runs) -> list[int]:
    sets = [{seed for (c, s, seed) in runs if (c, s) == key} for key in keys]
    return sorted(set.intersection(*sets)) if sets else []


def matched_pairs(design: Design, runs, scores, letter: str):
    """(usable, skipped) for technique ``letter``: every (cell, without, with, seeds) where both
    strategies of a cell differ by ``letter`` alone and have 2+ seeds finished in common."""
    usable, skipped = [], 0
    for cell, spec in design.cells.items():
        for without in spec["strategies"]:
            letters = parse_strategy(without)
            if letter in letters or _strategy_name(letters | {letter}) not in spec["strategies"]:
                continue
            with_ = _strategy_name(letters | {letter})
            seeds = _common_seeds([(cell, without), (cell, with_)], runs)
            if len(seeds) >= 2 and all(
                (cell, s, seed) in scores for s in (without, with_) for seed in seeds
            ):
                usable.append((cell, without, with_, seeds))
            else:
                skipped += 1
    return usable, skipped


def _effects(usable, runs, scores, finals) -> list[str]:
    """The effect columns for matched ``usable`` pairs (seeds x pairs matrices): P(with >
    without) of the normalised score and of the final score, and the geometric mean ratio of
    steps to the first and to the stable convergence, each [95% stratified bootstrap CI]."""
    from rliable import metrics

    n = min(len(seeds) for *_, seeds in usable)
    out = []
    for values in (scores, finals):
        with_, without = (
            _matched(usable, n, side, lambda c, s, k, v=values: v[(c, s, k)]) for side in (1, 0)
        )
        out.append(_interval((with_, without), metrics.probability_of_improvement))
    for unit in ("steps", "stable"):
        with_, without = (
            _matched(usable, n, side, lambda c, s, k, u=unit: runs[(c, s, k)].to_convergence(u)[0])
            for side in (1, 0)
        )
        out.append(_interval((with_, without), lambda a, b: math.exp(np.mean(np.log(a / b)))))
    return [f"{p:.2f} [{lo:.2f}, {hi:.2f}]" for p, lo, hi in out]


EFFECT_HEADER = (
    "P(with > without), score | P(with > without), final score "
    "| steps to convergence, with / without | steps to stable convergence, with / without"
)


def resolution_table(design: Design, runs, scores) -> str:
    """Per cell, whether it can tell strategies apart: the eval spacing (median env steps
    between evals), the spread of steps to convergence across its runs (interquartile range)
    and their ratio (above 1/5 the cell partly measures its eval grid), and Kruskal-Wallis
    p-values for "the strategies differ" on the normalised score and on steps to convergence."""
    lines = [
        "| cell | runs | eval spacing (env steps) | steps to convergence, IQR | spacing / IQR "
        "| Kruskal-Wallis p, score | Kruskal-Wallis p, steps |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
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
        lines.append(
            f"| {cell} | {len(cell_runs)} | {_fmt(spacing)} | {_fmt(iqr)} | {ratio:.2f}{flag} "
            f"| {score_p} | {steps_p} |"
        )
    return "\n".join(lines)


def _kruskal_p(cell_runs, strategies, value) -> str:
    """Kruskal-Wallis p-value over the strategies with 2+ runs; n/a when fewer than 2 such, or
    every value is the same."""
    from scipy.stats import kruskal

    groups = [[value(r) for r in cell_runs if r.strategy == s] for s in strategies]
    groups = [[x for x in g if x is not None] for g in groups]
    groups = [g for g in groups if len(g) >= 2]
    if len(groups) < 2 or len({x for g in groups for x in g}) < 2:
        return "n/a"
    return f"{kruskal(*groups).pvalue:.2g}"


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
        n = min(len(seeds) for *_, seeds in usable)
        effects = " | ".join(_effects(usable, runs, scores, finals))
        lines.append(f"| {letter.upper()} | {len(usable)} | {n} | {effects} |")
    if skipped:
        lines.append("")
        lines.append(
            f"Left out: {skipped} matched cells with fewer than 2 seeds finished in both "
            "(listed under Missing)."
        )
    return "\n".join(lines)


def cell_effects(design: Design, runs, scores, finals) -> tuple[str, list[str]]:
    """Each technique in each cell, so that no aggregate hides a cell where it hurts: the same
    columns as ``technique_effects`` for one (cell, without, with) pair at a time. Returns the
    table and the pairs where the technique hurts (the score's P(with > without) CI below 0.5)."""
    lines = [
        f"| technique | cell | without -> with | seeds | {EFFECT_HEADER} |",
        "| --- | --- | --- | ---: | --- | --- | --- | --- |",
    ]
    harms = []
    for letter in "cph":
        usable, _ = matched_pairs(design, runs, scores, letter)
        for pair in usable:
            cell, without, with_, seeds = pair
            effects = _effects([pair], runs, scores, finals)
            if float(effects[0].split("[")[1].split(",")[1].rstrip("]")) < 0.5:
                harms.append(f"{letter.upper()} on {cell} (`{without}` -> `{with_}`)")
            lines.append(
                f"| {letter.upper()} | {cell} | `{without}` -> `{with_}` | {len(seeds)} "
                f"| {' | '.join(effects)} |"
            )
    return "\n".join(lines), harms


def _interval(scores, func) -> tuple[float, float, float]:
    """(point, lower, upper) of ``func`` with rliable's stratified bootstrap (95%, seeded).
    ``scores``: a runs x tasks matrix, or a tuple of them (resampled independently)."""
    from rliable import library as rly

    with warnings.catch_warnings():  # arch's notice on RandomState
        warnings.simplefilter("ignore", FutureWarning)
        point, ci = rly.get_interval_estimates(
            {"x": scores},
            lambda *m: np.array([func(*m)]),
            reps=BOOTSTRAP_REPS,
            random_state=np.random.RandomState(0),
        )
    lo, hi = np.ravel(ci["x"])
    return float(np.ravel(point["x"])[0]), float(lo), float(hi)


def _matched(usable, n: int, side: int, value) -> np.ndarray:
    """seeds x matched cells of ``value(cell, strategy, seed)``; side 0 = without, 1 = with."""
    return np.array(
        [[value(c, pair[side], seeds[k]) for c, *pair, seeds in usable] for k in range(n)]
    )


def _strategy_name(letters: frozenset[str]) -> str:
    return next(s for s in STRATEGIES if parse_strategy(s) == letters)


def aggregate(design: Design, runs, scores, fig_dir: Path) -> str:
    """IQM of the normalised score with stratified-bootstrap CIs, and performance profiles, over
    two groups of cells: those where all 8 strategies apply, and all cells for the 4 without H."""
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
        score_dict = {}
        for strategy in strategies:
            seeds = _common_seeds([(c, strategy) for c in group_cells], runs)
            seeds = [s for s in seeds if all((c, strategy, s) in scores for c in group_cells)]
            if len(seeds) >= 2 and group_cells:
                score_dict[strategy] = np.array(
                    [[scores[(c, strategy, s)] for c in group_cells] for s in seeds]
                )
        out += [f"### IQM of the normalised score: {title}", ""]
        out.append(f"Cells: {', '.join(group_cells) or 'none'}.")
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
        path = _plot_profiles(score_dict, fig_dir / f"profiles_{len(strategies)}.png", title)
        out.append("")
        out.append(f"![performance profiles]({path.parent.name}/{path.name})")
        out.append("")
    return "\n".join(out)


def _plot_profiles(score_dict, path: Path, title: str) -> Path:
    plt = pyplot()
    from rliable import library as rly

    taus = np.linspace(-0.25, 1.25, 61)
    with warnings.catch_warnings():  # arch's notice on RandomState
        warnings.simplefilter("ignore", FutureWarning)
        profiles, cis = rly.create_performance_profile(score_dict, taus, reps=BOOTSTRAP_REPS)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for i, (strategy, profile) in enumerate(profiles.items()):
        ax.plot(taus, profile, color=f"C{i}", label=strategy)
        ax.fill_between(taus, cis[strategy][0], cis[strategy][1], color=f"C{i}", alpha=0.15, lw=0)
    ax.set_xlabel(r"normalised score $\tau$ (0 random, 1 threshold)")
    ax.set_ylabel(r"fraction of runs with score > $\tau$")
    ax.set_title(f"performance profiles: {title}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def capacity_sweep(design: Design, runs, scores, fig_dir: Path) -> str:
    """Cells of one task that differ in ``replay.capacity``: steps to convergence and normalised
    score against the capacity, one line a strategy (the CER paper's buffer-size figure)."""
    by_task: dict[str, list[tuple[int, str]]] = {}
    for cell, spec in design.cells.items():
        caps = [o.split("=", 1)[1] for o in spec["overrides"] if o.startswith("replay.capacity=")]
        if caps:
            by_task.setdefault(spec["task"], []).append((int(float(caps[-1])), cell))
    by_task = {t: sorted(v) for t, v in by_task.items() if len(v) > 1}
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


def bitflip_figure(rows: list[dict], path: Path) -> Path:
    """The HER paper's Figure 1 from ``benchmarks/bitflip.py``'s results (one JSON object a
    run): success rate against n, DQN and DQN+HER, a dot per seed and a line through the means."""
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for i, (strategy, label) in enumerate((("baseline", "DQN"), ("h", "DQN+HER"))):
        mine = [r for r in rows if r["strategy"] == strategy]
        ns = sorted({r["n"] for r in mine})
        if not ns:
            continue
        ax.scatter(
            [r["n"] for r in mine], [r["success"] for r in mine], color=f"C{i}", s=14, alpha=0.7
        )
        means = [np.mean([r["success"] for r in mine if r["n"] == n]) for n in ns]
        ax.plot(ns, means, color=f"C{i}", marker="o", label=f"{label} (mean; dots: seeds)")
    ax.axhline(0.9, color="k", ls="--", lw=0.7, label="0.9")
    ax.set_xlabel("number of bits n")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("BitFlip-n (HER paper, Figure 1)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# benchmarks/bitflip.py's sweep (its defaults): Figure 1's design, so the report can say what of
# it has not run. The budget grows with n: frames_per_bit x n up to n = 40, x growth per 10 bits
# beyond (HER needs ~3x the frames per 10 more bits here).
BITFLIP_NS = (10, 20, 30, 40, 50, 64)
BITFLIP_SEEDS = (0, 1, 2)
BITFLIP_METHODS = {"DQN": "baseline", "DQN+HER": "h"}
BITFLIP_FRAMES_PER_BIT, BITFLIP_GROWTH = 2500, 3.0


def bitflip_budget(
    n: int, frames_per_bit: int = BITFLIP_FRAMES_PER_BIT, growth: float = BITFLIP_GROWTH
) -> int:
    """Frames for BitFlip-n: ``frames_per_bit * n``, times ``growth`` per 10 bits past 40."""
    return int(round(frames_per_bit * n * growth ** max(0.0, (n - 40) / 10), -3))


def bitflip_section(jsonl: Path, fig_dir: Path) -> str:
    """Figure 1 at the sweep's budgets (runs at other budgets, from earlier budget rules, are
    left out), and the design's runs that have not run yet."""
    rows = [json.loads(line) for line in Path(jsonl).read_text().splitlines() if line.strip()]
    budgets = {n: bitflip_budget(n) for n in sorted({*BITFLIP_NS, *(r["n"] for r in rows)})}
    rows = [r for r in rows if r["budget_frames"] == budgets[r["n"]]]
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
        dqn, her = (_per_seed(rows, n, s, "success") for s in BITFLIP_METHODS.values())
        frames = _per_seed(rows, n, "h", "frames_to_0.9")
        lines.append(f"| {n} | {budgets[n]:,} | {dqn} | {her} | {frames} |")
    lines += ["", f"![BitFlip-n]({path.parent.name}/{path.name})"]
    done = {(r["n"], r["strategy"], r["seed"]) for r in rows}
    missing = []
    for n in BITFLIP_NS:
        for name, strategy in BITFLIP_METHODS.items():
            seeds = [s for s in BITFLIP_SEEDS if (n, strategy, s) not in done]
            if seeds:
                missing.append(f"{name} n={n} seeds {', '.join(map(str, seeds))}")
    if missing:
        lines += [
            "",
            f"Not run yet: {'; '.join(missing)}. `python benchmarks/bitflip.py` runs them "
            "(and skips the runs above).",
        ]
    return "\n".join(lines)


def _per_seed(rows: list[dict], n: int, strategy: str, field: str) -> str:
    """One field of the runs of (n, strategy), seed by seed: "0.93 / 0.95 / -"."""
    mine = sorted(
        (r for r in rows if r["n"] == n and r["strategy"] == strategy), key=lambda r: r["seed"]
    )
    if not mine:
        return "not run"
    fmt = "{:.2f}" if field == "success" else "{:,}"
    return " / ".join("-" if r[field] is None else fmt.format(r[field]) for r in mine)


def missing_runs(design: Design, runs) -> list[str]:
    out = []
    for cell, spec in design.cells.items():
        for strategy in spec["strategies"]:
            seeds = [s for s in range(spec["seeds"]) if (cell, strategy, s) not in runs]
            if seeds:
                out.append(f"{cell} `{strategy}`: seeds {', '.join(map(str, seeds))}")
    return out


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
        "To the first eval from which every later eval of the run reaches the threshold (no "
        "confirmation run); a run whose last eval is below it counts at its budget.",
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


def technique_section(design: Design, runs, scores, finals) -> list[str]:
    """Each technique's effect over matched cells, then in each cell, naming where it hurts."""
    per_cell, harms = cell_effects(design, runs, scores, finals)
    return [
        "## Per technique",
        "",
        "Score: the normalised area under the eval curve; final score: the mean of the last "
        f"{FINAL_FRACTION:.0%} of the evals on the same scale. Steps to stable convergence: to the "
        "first eval from which every later eval of the run is at the threshold or above (the "
        "first crossing counts an eval that may fall back). A run that did not converge counts at "
        "its budget. Intervals: rliable's stratified bootstrap at a nominal 95%; with 5-10 seeds a "
        "cell, a percentile bootstrap covers less than its nominal level.",
        "",
        technique_effects(design, runs, scores, finals),
        "",
        "### Per cell",
        "",
        "Each technique in each cell where both strategies ran (a pair of strategies that differ "
        "by that letter alone), so that an aggregate does not hide a cell where it hurts.",
        "",
        per_cell,
        "",
        (
            "Where the technique hurts (the score's P(with > without) CI lies below 0.5): "
            + "; ".join(harms)
            + "."
        )
        if harms
        else "No cell where a technique's score CI lies below 0.5.",
        "",
    ]


def write_report(
    study_dir: Path, seed_table: Path | None = SEED_TABLE, bitflip: Path | None = None
) -> Path:
    """Write ``<study_dir>/report.md`` and ``<study_dir>/figures/``; returns the report's path."""
    study_dir = Path(study_dir)
    design = load_design(study_dir)
    runs, notes = load_runs(study_dir, design)
    fig_dir = study_dir / "figures"
    fig_dir.mkdir(exist_ok=True)
    seeds = seed_table and read_seed_table(seed_table)
    scores, randoms = normalised_scores(design, runs)
    finals = final_scores(runs, randoms)
    expected = sum(len(s["strategies"]) * s["seeds"] for s in design.cells.values())
    missing = missing_runs(design, runs)
    parts = [
        f"# Study `{design.name}`",
        "",
        f"Made by `python -m chapter_trl.report {study_dir}"
        + (f" --bitflip {bitflip}" if bitflip is not None else "")
        + "` from the run folders under "
        f"`{study_dir}/runs` ({len(runs)} of {expected} runs finished). Run or complete the "
        f"study with `python recipes/study.py study={design.name}`.",
        "",
        *convergence_section(design, runs, seeds),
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
        "(see `chapter_trl/report.py`). Random policy's score per cell: "
        + ", ".join(
            f"{c} {v:.1f}" if v is not None else f"{c} (no run yet)" for c, v in randoms.items()
        )
        + ".",
        "",
        "## Can each cell tell strategies apart?",
        "",
        "Eval spacing against the spread of steps to convergence over the cell's runs: where the "
        "spacing is above a fifth of the spread (coarse), steps to convergence partly measure "
        "the eval grid. Kruskal-Wallis tests whether the cell's strategies differ at all (small p: "
        "they do), on the normalised score and on steps to convergence.",
        "",
        resolution_table(design, runs, scores),
        "",
        *technique_section(design, runs, scores, finals),
        "## Across tasks",
        "",
        aggregate(design, runs, scores, fig_dir),
        "",
    ]
    sweep = capacity_sweep(design, runs, scores, fig_dir)
    if sweep:
        parts += [sweep, ""]
    if bitflip is not None:
        parts += [bitflip_section(bitflip, fig_dir), ""]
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


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("study_dir", type=Path, help="a study folder (study.dir)")
    parser.add_argument("--no-seed-table", action="store_true", help="leave the seed paper out")
    parser.add_argument("--bitflip", type=Path, help="benchmarks/bitflip.py's results: Figure 1")
    args = parser.parse_args(argv)
    path = write_report(args.study_dir, None if args.no_seed_table else SEED_TABLE, args.bitflip)
    print(path)


if __name__ == "__main__":
    main()
