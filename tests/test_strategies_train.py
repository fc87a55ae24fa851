"""All 8 strategies build from the config and train DQN for a few thousand frames."""

import pytest
import torch

from chapter_trl.algos.dqn import make_agent
from chapter_trl.envs.tasks import get_task
from chapter_trl.loop import build_replay_buffer, train
from chapter_trl.replay import STRATEGIES


@pytest.mark.parametrize("n_envs", [1, 4])
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_strategy_trains_dqn(strategy, n_envs, dqn_cfg, monkeypatch):
    task = "BitFlip-8" if "h" in strategy else "CartPole-v1"
    cfg = dqn_cfg(
        f"task={task}",
        f"replay.strategy={strategy}",
        f"collector.n_envs={n_envs}",
        "total_frames=3000",
        "collector.init_random_frames=512",
        "stop_on_convergence=false",
    )
    # keep the buffer the loop builds, to look at its priorities afterwards
    built = {}

    def spy(cfg, task):
        built["rb"] = build_replay_buffer(cfg, task)
        return built["rb"]

    monkeypatch.setattr("chapter_trl.loop.build_replay_buffer", spy)
    summary = train(cfg, make_agent)
    assert summary["frames"] == 3000 and summary["updates"] == (3000 - 512) // 2
    rb = built["rb"]
    assert len(rb) == 3000
    if "p" in strategy:
        sampler = getattr(rb.sampler, "base", rb.sampler)
        tree = torch.tensor([sampler._sum_tree[i] for i in range(len(rb))])
        assert tree.unique().numel() > 100, "priorities did not change from their initial value"
        assert sampler.beta > 0.9  # annealed towards 1 over the run
    batch = rb.sample()
    if "h" in strategy:  # relabelled rows carry their new goal's reward, recomputed
        relabelled = batch["her_relabelled"]
        assert relabelled.any()
        goals = get_task(task).goal_functions
        reward = goals.compute_reward(batch["next", "achieved_goal"], batch["desired_goal"], batch)
        torch.testing.assert_close(
            batch["next", "reward"][relabelled],
            reward.reshape(batch["next", "reward"].shape)[relabelled],
        )
    else:
        assert "her_relabelled" not in batch.keys()
