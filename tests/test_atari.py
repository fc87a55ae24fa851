"""Atari through ALE (the atari extra): DQN's preprocessing on gymnasium's v5 envs, the zoo's
settings as a tuned file, rewards clipped for the loss only."""

from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from chapter_trl.algos import ALGORITHMS
from chapter_trl.checkpoint import read_checkpoint
from chapter_trl.config import ConfigError, load_config, validate
from chapter_trl.envs import make_env, make_gym_env
from chapter_trl.envs.tasks import get_task
from chapter_trl.loop import build_replay_buffer, train
from chapter_trl.replay import load_buffer_state_dict, make_replay_buffer
from tests.helpers.runs import train_stopped_after

pytest.importorskip("ale_py", reason="the atari extra")
pytest.importorskip("cv2", reason="the atari extra (opencv, for gymnasium's preprocessing)")


def test_an_atari_task_gives_four_stacked_84x84_grey_frames_with_sticky_actions():
    env = make_gym_env(get_task("ALE/Breakout-v5"))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    assert env.action_space.n == 4
    assert env.unwrapped.spec.kwargs["repeat_action_probability"] == 0.25  # Machado et al.
    before = obs
    obs, *_ = env.step(1)
    # the stack slides by one frame a step: the newest three of before are the oldest of now
    np.testing.assert_array_equal(obs[:3], before[1:])
    assert get_task("ALE/Breakout-v5").threshold is None


def test_an_unknown_game_is_named():
    with pytest.raises(ConfigError, match="ALE/NoSuchGame-v5 is not an ALE game"):
        make_gym_env(get_task("ALE/NoSuchGame-v5"))


def test_the_tuned_file_gives_the_zoos_atari_dqn_and_validates():
    cfg = load_config("dqn", ["task=ALE/Pong-v5"])
    assert cfg.tuned == "ALE" and cfg.network.type == "nature_cnn"
    assert (cfg.optim.lr, cfg.optim.utd, cfg.replay.batch_size) == (1e-4, 0.25, 32)
    validate(cfg, make_agent=ALGORITHMS["dqn"].make_agent)


def test_rewards_are_clipped_in_sampled_batches_and_stored_as_the_game_gave_them(dqn_cfg):
    cfg = dqn_cfg("task=ALE/Breakout-v5", "replay.capacity=64")
    rb = build_replay_buffer(cfg, get_task(cfg.task))
    n = 16
    reward = torch.linspace(-4, 4, n).unsqueeze(-1)
    frames = torch.zeros(n, 4, 84, 84, dtype=torch.uint8)
    rb.extend(
        TensorDict(
            {
                "observation": frames,
                "action": torch.zeros(n, dtype=torch.int64),
                "next": {"observation": frames, "reward": reward},
            },
            [n],
        )
    )
    batch = rb.sample()
    expected = reward[batch["index"]].clamp(-1, 1)
    torch.testing.assert_close(batch["next", "reward"], expected)
    torch.testing.assert_close(rb.storage._storage["next", "reward"][:n], reward)
    assert rb.storage.frames.dtype == torch.uint8  # the tuned file's frames storage


def _random_collector(task, frames: int, frames_per_batch: int, n_envs: int = 1):
    """Random actions on ``task``'s ALE envs, through the collector's layout."""
    from chapter_trl.collector import EnvCollector

    return EnvCollector(
        lambda: make_gym_env(task),
        None,
        lambda n: torch.randint(4, (n,)),
        frames_per_batch=frames_per_batch,
        total_frames=frames,
        init_random_frames=frames,
        n_envs=n_envs,
        seed=0,
    )


def test_frames_storage_gives_back_the_envs_stacks(dqn_cfg):
    """Real ALE stacks through the collector's layout: the frames storage samples what a plain
    storage does, with the same draws, at about one frame a transition."""
    task = get_task("ALE/Breakout-v5")
    collector = _random_collector(task, frames=400, frames_per_batch=8, n_envs=2)
    buffers = [
        make_replay_buffer(
            "cp", 300, 32, storage=s, n_envs=2, generator=torch.Generator().manual_seed(0)
        )
        for s in ("tensor", "frames")
    ]
    for data in collector:
        data = data.reshape(-1).exclude(
            "is_init", ("next", "episode_reward"), ("next", "step_count")
        )
        for rb in buffers:
            rb.extend(data)
    plain, frames = buffers
    for _ in range(3):
        a, b = plain.sample(), frames.sample()
        assert torch.equal(a["observation"], b["observation"])
        assert torch.equal(a["next", "observation"], b["next", "observation"])
    assert frames.storage.frames.shape[1:] == (84, 84)


def test_the_compiled_update_compiles_once_on_frame_stacks(dqn_cfg):
    """The frames storage hands out its stacks as windows of one larger tensor, a copy of a
    batch (``clone``) has them contiguous: the compiled update takes either in one layout, so it
    compiles once."""
    from chapter_trl.algos import dqn
    from chapter_trl.algos.compiled import compiler_found

    if not compiler_found():
        pytest.skip("no C++ compiler for inductor's CPU backend")
    cfg = dqn_cfg("task=ALE/Breakout-v5", "loss.lean=true", "optim.compile=true")
    task = get_task(cfg.task)
    collector = _random_collector(task, frames=300, frames_per_batch=50)
    rb = build_replay_buffer(cfg, task)
    for data in collector:
        rb.extend(
            data.reshape(-1).exclude("is_init", ("next", "episode_reward"), ("next", "step_count"))
        )
    agent = dqn.make_agent(cfg, make_env(task, 0))
    batches = [rb.sample() for _ in range(6)]
    batches[0] = batches[0].clone()
    assert len({b["observation"].stride() for b in batches}) > 1  # the case this is about
    agent.update(batches[0])
    with torch._dynamo.config.patch(error_on_recompile=True):
        for b in batches[1:]:
            loss, td_abs = agent.update(b)
    assert torch.isfinite(loss) and td_abs.shape == (32,)


def test_a_stopped_and_resumed_atari_run_keeps_its_frame_stacks_whole(dqn_cfg, monkeypatch):
    """The frames storage through a run stopped at a checkpoint and resumed: ALE's envs come back
    as fresh envs (their state is not plain data), so the resumed run restarts its episode, and
    the storage must start the new stacks from their own frames. Read back from the last
    checkpoint, every transition's stacks are frame stacks (the next observation is the
    observation shifted by one frame), each transition continues the one before it within an
    episode, and the one after the cut starts afresh."""
    cfg = dqn_cfg(
        "task=ALE/Breakout-v5",
        "collector.frames_per_batch=4",
        "collector.init_random_frames=64",
        "total_frames=256",
        "replay.capacity=1000",
        "optim.compile=false",
        "stop_on_convergence=false",
        "eval.every_frames=100000",
        "resume=auto",
    )
    make_agent = ALGORITHMS["dqn"].make_agent
    stopped = train_stopped_after(32, cfg, make_agent, monkeypatch)
    assert stopped["stopped_early"] and stopped["frames"] == 128
    resumed = train(cfg, make_agent)
    assert resumed["frames"] == 256 and not resumed["stopped_early"]
    state, _ = read_checkpoint(Path(cfg.run_dir))
    rb = build_replay_buffer(cfg, get_task("ALE/Breakout-v5"))
    load_buffer_state_dict(rb, state["buffer"])
    assert type(rb.storage).__name__ == "FrameStackStorage" and len(rb) == 256
    data = rb.storage.get(torch.arange(256))
    obs, nxt, done = data["observation"], data["next", "observation"], data["next", "done"]
    stack_dim = 1 + list(obs.shape[1:]).index(4)  # the 4 stacked frames' dimension
    assert torch.equal(nxt.narrow(stack_dim, 0, 3), obs.narrow(stack_dim, 1, 3))
    follows = [i for i in range(255) if not done[i].any() and i != 127]
    assert all(torch.equal(obs[i + 1], nxt[i]) for i in follows)
    assert not torch.equal(obs[128], nxt[127])  # the resumed run's fresh episode
