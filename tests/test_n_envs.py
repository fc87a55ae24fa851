"""collector.n_envs: several envs in lock-step, for every strategy, learning as with one."""

import pytest
import torch

from chapter_trl.algos.dqn import make_agent
from chapter_trl.loop import build_replay_buffer, train


def test_cer_puts_the_newest_transition_of_each_env_in_every_batch(dqn_cfg, monkeypatch):
    cfg = dqn_cfg(
        "replay.strategy=c",
        "collector.n_envs=4",
        "total_frames=2000",
        "collector.init_random_frames=256",
        "stop_on_convergence=false",
    )
    seen = {"batches": 0}

    def spy(cfg, task):
        rb = build_replay_buffer(cfg, task)
        extend, sample = rb.extend, rb.sample

        def remember(data):
            # the loop writes time-major [T, n_envs] flattened: the last 4 rows are each env's
            # newest transition
            seen["newest"] = data[-4:]["next", "observation"].clone()
            return extend(data)

        def check():
            batch = sample()
            newest = batch[-4:]["next", "observation"]
            assert torch.equal(newest, seen["newest"])
            seen["batches"] += 1
            return batch

        rb.extend, rb.sample = remember, check
        return rb

    monkeypatch.setattr("chapter_trl.loop.build_replay_buffer", spy)
    summary = train(cfg, make_agent)
    assert summary["frames"] == 2000 and seen["batches"] == summary["updates"] > 800


def test_n_envs_runs_the_same_frames_and_updates_and_counts_every_episode(dqn_cfg, tmp_path):
    runs = {}
    for n in (1, 4):
        cfg = dqn_cfg(
            f"collector.n_envs={n}",
            "total_frames=3000",
            "collector.init_random_frames=512",
            "stop_on_convergence=false",
            f"run_dir={tmp_path / str(n)}",
        )
        runs[n] = train(cfg, make_agent)
    assert runs[1]["frames"] == runs[4]["frames"] == 3000  # exactly the budget
    assert runs[1]["updates"] == runs[4]["updates"] == (3000 - 512) // 2
    # CartPole episodes under a mostly random policy last ~20 steps: ~150 of them either way
    assert 0.5 < runs[4]["episodes"] / runs[1]["episodes"] < 2


@pytest.mark.slow
def test_dqn_with_four_envs_learns_cartpole(dqn_cfg):
    """Four envs learn: a greedy eval mean of 150 within 16k frames (random play scores ~20;
    seeds 0 and 1 passed 150 by 9k frames and peaked near 300 by 20k). The full solve (a
    confirmed 475) is test_dqn_learns' (one env): with 4 envs it took 34k-60k+ frames by seed."""
    summary = train(
        dqn_cfg("seed=0", "collector.n_envs=4", "total_frames=16000"),
        make_agent,
    )
    assert summary["frames"] == 16000
    assert summary["best_eval_mean"] >= 150, summary


@pytest.mark.slow
def test_her_with_four_envs_solves_bitflip_15(dqn_cfg):
    summary = train(
        dqn_cfg(
            "task=BitFlip-15",
            "replay.strategy=h",
            "collector.n_envs=4",
            "total_frames=8000",
            "stop_on_convergence=false",
        ),
        make_agent,
    )
    assert summary["success_rate"] >= 0.9 and summary["converged"], summary
