"""``python -m chapter_trl.report <study folder>``: ``report.md`` and its figures, from run folders.

``--with <another study folder>`` (repeatable) puts further studies' cells in the same report
(``io.join_studies``; ``sections.aggregate.compared_cells`` and ``study_groups`` say which cells
each part covers).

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
  within the uniform-random warm-up (pooled over the cell's runs); where the warm-ups end no
  episode, the same policy's mean return over whole episodes, measured by
  ``python -m chapter_trl.report.random_policy <study folder>`` into its ``random_policy.json``;
  0 on success-rate tasks.
- per technique (C, P, H): rliable's probability of improvement of "with" over "without" on
  matched cells (same task, same other letters, same seeds), and the geometric mean ratio of
  steps to convergence, each with a stratified-bootstrap 95% CI; where matched cells have
  different seed counts, each with all of its seeds (``stats.ragged_interval``).
- across tasks: rliable's IQM of the normalised score with stratified-bootstrap CIs, and
  performance profiles.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from chapter_trl.report.format import MARK
from chapter_trl.report.io import SEED_TABLE, Design, Run, join_studies, load_design, load_runs
from chapter_trl.report.plots import thousands
from chapter_trl.report.sections.bitflip import bitflip_section
from chapter_trl.report.sections.effects import (
    Comparison,
    cell_effects,
    comparisons,
    technique_effects,
)
from chapter_trl.report.sections.resolution import resolution_table
from chapter_trl.report.stats import (
    cell_stats,
    final_scores,
    median_interval,
    normalised_auc,
    normalised_scores,
    ragged_improvement,
    ragged_interval,
    ragged_log_ratio,
)
from chapter_trl.report.write import write_report

__all__ = [
    "MARK",
    "SEED_TABLE",
    "Comparison",
    "Design",
    "Run",
    "bitflip_section",
    "cell_effects",
    "cell_stats",
    "comparisons",
    "final_scores",
    "join_studies",
    "load_design",
    "load_runs",
    "main",
    "median_interval",
    "normalised_auc",
    "normalised_scores",
    "ragged_improvement",
    "ragged_interval",
    "ragged_log_ratio",
    "resolution_table",
    "technique_effects",
    "thousands",
    "write_report",
]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("study_dir", type=Path, help="a study folder (study.dir)")
    parser.add_argument("--no-seed-table", action="store_true", help="leave the seed paper out")
    parser.add_argument("--bitflip", type=Path, help="experiments/bitflip.py's results: Figure 1")
    parser.add_argument(
        "--with",
        dest="also",
        type=Path,
        action="append",
        default=[],
        metavar="STUDY_DIR",
        help="another study folder whose cells the report shows too (repeatable); the report "
        "is written in the first",
    )
    args = parser.parse_args(argv)
    seed_table = None if args.no_seed_table else SEED_TABLE
    path = write_report(args.study_dir, seed_table, args.bitflip, tuple(args.also))
    print(path)
