"""The random policy measured over whole episodes (``chapter_trl.report.random_policy``), for the
cells whose warm-ups end no episode (MountainCarContinuous-v0-goal)."""

from __future__ import annotations

import json
import math

import pytest
from omegaconf import OmegaConf

from chapter_trl.report import load_design
from chapter_trl.report.random_policy import main, random_returns

CELL = "MountainCarContinuous-v0-goal"


def test_mountaincar_continuous_random_returns_match_the_reward_formula():
    """Uniform a in [-1, 1] for 999 steps (the flag is out of the random policy's reach) and a
    reward of -0.1 a^2 a step: E = -0.1 * 999 / 3, Var = 0.01 * 999 * (E[a^4] - E[a^2]^2) with
    E[a^4] = 1/5, E[a^2] = 1/3. Each episode within 4 sd of the mean, and seeded."""
    returns, lengths = random_returns(CELL, episodes=4, seed=3)
    mean, sd = -0.1 * 999 / 3, math.sqrt(0.01 * 999 * (1 / 5 - 1 / 9))
    assert lengths == [999] * 4
    assert all(abs(r - mean) < 4 * sd for r in returns), returns
    assert len(set(returns)) == 4  # each episode draws its own actions
    assert random_returns(CELL, episodes=4, seed=3)[0] == returns
    assert random_returns(CELL, episodes=1, seed=4)[0] != returns[:1]


@pytest.fixture
def study_dir(tmp_path):
    cell = {"recipe": "ddpg", "task": CELL, "strategies": ["baseline"], "seeds": 1}
    OmegaConf.save(
        OmegaConf.create({"name": "s", "cells": {CELL: {**cell, "overrides": []}}}),
        tmp_path / "study.yaml",
    )
    return tmp_path


def test_the_cli_writes_what_the_report_reads(study_dir, capsys):
    main([str(study_dir), "--cell", CELL, "--episodes", "2", "--seed", "5"])
    entry = json.loads((study_dir / "random_policy.json").read_text())[CELL]
    returns, _ = random_returns(CELL, episodes=2, seed=5)
    assert entry["returns"] == [round(r, 4) for r in returns]
    assert entry["mean_return"] == pytest.approx(sum(returns) / 2)
    assert entry["episodes"] == 2 and entry["mean_length"] == 999
    assert entry["command"].endswith(f"--cell {CELL} --episodes 2 --seed 5")
    assert load_design(study_dir).random_policy == {CELL: entry}
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])[CELL]["episodes"] == 2


def test_the_cli_names_a_cell_that_is_not_the_studys(study_dir):
    with pytest.raises(ValueError, match=r"--cell 'CartPole-v1' is not a cell of .*; allowed: Mo"):
        main([str(study_dir), "--cell", "CartPole-v1", "--episodes", "1"])
    assert not (study_dir / "random_policy.json").exists()


def test_the_cli_without_cells_measures_nothing_when_no_cell_is_unscored(study_dir, capsys):
    """No finished run: no cell lacks warm-up episodes, so it asks for --cell."""
    with pytest.raises(SystemExit):
        main([str(study_dir)])
    assert "name --cell" in capsys.readouterr().err


def test_the_cli_without_cells_measures_the_cells_whose_warm_ups_ended_no_episode(study_dir):
    from tests.helpers.study_folders import write_run

    folder = write_run(study_dir, CELL, "baseline", 0, converged_at=None, eval_curve=[(500, -30)])
    (folder / "logs/scalars/train/episode_length.csv").write_text("1,999\n")  # > its warm-up
    main([str(study_dir), "--episodes", "1"])
    assert list(json.loads((study_dir / "random_policy.json").read_text())) == [CELL]
