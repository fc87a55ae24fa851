"""The report's return over training, for cells without a solved score (MinAtar, Atari): each
run's mean training return against its episodes, the per-cell exact tests on it (a technique,
and replay against none), and no such section where every task has a threshold."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from chapter_trl.report import write_report
from chapter_trl.report.significance import mann_whitney
from tests.helpers.study_folders import BUDGET, write_run

SEEDS = 4  # the fewest a side whose exact two-sided p can be below 0.05 (2/70)


def _episodes(folder: Path, returns: list[float], length: int = 100) -> None:
    """Replace a run's training episodes: ``returns``, each ``length`` frames."""
    train = folder / "logs" / "scalars" / "train"
    (train / "episode_length.csv").write_text(
        "".join(f"{i + 1},{length}\n" for i in range(len(returns)))
    )
    (train / "episode_return.csv").write_text(
        "".join(f"{i + 1},{r}\n" for i, r in enumerate(returns))
    )


def _unsolved_study(root: Path, p_offset: float) -> None:
    """Cell G (baseline, p) and G-noreplay (baseline, a buffer of one), 4 seeds, no threshold.
    Ten episodes of 100 frames a run: the last 10% of the 1,000 frames holds the last episode
    alone (the one ending at frame 900 is outside it)."""
    common = ["total_frames=1000"]
    cells = {
        "G": {"recipe": "dqn", "task": "G", "strategies": ["baseline", "p"], "seeds": SEEDS,
              "overrides": common},
        "G-noreplay": {"recipe": "dqn", "task": "G", "strategies": ["baseline"], "seeds": SEEDS,
                       "overrides": [*common, "replay.capacity=1", "replay.batch_size=1"]},
    }  # fmt: skip
    OmegaConf.save(OmegaConf.create({"name": "pixels", "cells": cells}), root / "study.yaml")
    curve = [(500, 3.0), (1000, 4.0)]
    for k in range(SEEDS):
        last = {"baseline": 10.0 + k, "p": 10.0 + p_offset + k}
        for strategy, value in last.items():
            folder = write_run(root, "G", strategy, k, converged_at=None, eval_curve=curve,
                               threshold=None)  # fmt: skip
            _episodes(folder, [0.0] * 8 + [50.0, value])
        folder = write_run(root, "G-noreplay", "baseline", k, converged_at=None,
                           eval_curve=curve, threshold=None)  # fmt: skip
        _episodes(folder, [0.0] * 9 + [1.0 + k])


def _row(text: str, start: str) -> list[str]:
    line = next(x for x in text.splitlines() if x.startswith(start))
    return [c.strip() for c in line.strip("|").split("|")]


def test_training_return_is_the_mean_over_the_episodes_ending_in_a_window():
    from chapter_trl.report import Run

    run = Run(
        cell="G", strategy="baseline", seed=0, folder=Path("."), summary={"threshold": None},
        budget=BUDGET, warmup=0, eval_frames=np.zeros(0), eval_scores=np.zeros(0),
        random_returns=[], episode_returns=np.array([1.0, 2.0, 4.0, 8.0]),
        episode_ends=np.array([300.0, 600.0, 900.0, 1000.0]),
    )  # fmt: skip
    assert run.training_return() == pytest.approx(15 / 4)
    assert run.training_return(after=600) == pytest.approx(6.0)  # ends at 900 and 1000
    assert run.training_return(after=900) == 8.0  # an episode ending at 900 is not after it
    assert np.isnan(run.training_return(after=1000))
    assert run.training_return(after=300, until=900) == pytest.approx(3.0)  # ends at 600, 900
    assert np.isnan(run.training_return(after=300, until=500))


@pytest.mark.parametrize("p_offset,verdict", [(10.0, "helps"), (-5.0, "hurts")])
def test_unsolved_cells_are_tested_on_the_last_stretch_of_training_return(
    tmp_path, p_offset, verdict
):
    _unsolved_study(tmp_path, p_offset)
    text = write_report(tmp_path, seed_table=None).read_text()
    assert "## Return over training" in text
    # whole run: (50 + 10 + k) / 10 over k = 0..3; last stretch: 10 + k alone
    assert _row(text, "| G | `baseline` |")[3:5] == ["6.15 [6, 6.3]", "11.5 [10, 13]"]
    assert _row(text, "| G | `baseline` |")[5:] == ["4 [4, 4]"] * 2  # best and last eval
    p_value = mann_whitney([10 + p_offset + k for k in range(SEEDS)], [10 + k for k in range(4)])
    assert p_value == pytest.approx(2 / 70)
    row = _row(text, "| P | G |")
    assert row[2:4] == ["`baseline` -> `p`", "4"]
    assert row[6] == ("1.00" if verdict == "helps" else "0.00")
    # two testable comparisons, both at 2/70: Benjamini-Hochberg leaves each at 2/70
    assert row[7] == f"{2 / 70:.2g} ({2 / 70:.2g})" and row[9] == verdict
    replay = _row(text, "| replay | G |")
    assert replay[2:6] == ["G-noreplay -> G (`baseline`)", "4", "2.5", "11.5"]
    assert replay[9] == "helps"
    assert f"Where it {verdict}: P on G" in text
    assert "replay on G (G-noreplay -> G (`baseline`))" in text  # replay helps, not its absence


def test_no_training_return_section_where_every_task_has_a_threshold(tmp_path):
    cells = {"A": {"recipe": "dqn", "task": "A", "strategies": ["baseline"], "seeds": 2,
                   "overrides": []}}  # fmt: skip
    OmegaConf.save(OmegaConf.create({"name": "solved", "cells": cells}), tmp_path / "study.yaml")
    for k in range(2):
        write_run(tmp_path, "A", "baseline", k, converged_at=300, eval_curve=[(300, 1.0)])
    text = write_report(tmp_path, seed_table=None).read_text()
    assert "## Return over training" not in text and "## Missing" in text
