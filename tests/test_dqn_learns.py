"""A learning run that must reach a threshold: DQN on CartPole-v1, CPU, seeded."""

import json

import pytest

from chapter_trl.algos.dqn import make_agent
from chapter_trl.loop import train


@pytest.mark.slow
def test_dqn_solves_cartpole_within_budget(dqn_cfg, tmp_path):
    # seed 1 is one whose greedy policy is not good by luck early on: it has to learn
    summary = train(dqn_cfg("seed=1", "total_frames=60000"), make_agent, action="discrete")
    assert summary["best_eval_mean"] >= 195
    assert summary["converged"], summary
    assert summary["confirm_mean"] >= 475
    assert summary["frames"] <= 60000
    on_disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert (
        on_disk["converged"] and on_disk["steps_to_convergence"] == summary["steps_to_convergence"]
    )
