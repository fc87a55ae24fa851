"""Bad config fails before training; the message names the key, the value and what is allowed."""

import pytest

from chapter_trl.algos.dqn import make_agent
from chapter_trl.loop import train

BAD = [
    ("task=NoSuchTask-v9", "task='NoSuchTask-v9'", "CartPole-v1"),
    ("total_frames=0", "total_frames=0", "positive"),
    ("total_frames=-5", "total_frames=-5", "positive"),
    ("replay.batch_size=512 replay.capacity=100", "replay.batch_size=512", "replay.capacity=100"),
    ("exploration.eps_init=1.5", "exploration.eps_init=1.5", "[0, 1]"),
    ("exploration.eps_end=-0.1", "exploration.eps_end=-0.1", "[0, 1]"),
    ("logger.wandb.mode=sometimes", "logger.wandb.mode='sometimes'", "offline, online, disabled"),
    ("task=Pendulum-v1", "task='Pendulum-v1'", "discrete"),
    ("replay.strategy=xyz", "replay.strategy='xyz'", "chp"),
    ("target.type=lazy", "target.type='lazy'", "'hard' or 'soft'"),
    ("loss.gamma=1.5", "loss.gamma=1.5", "(0, 1]"),
]


@pytest.mark.parametrize("overrides,named,allowed", BAD, ids=[b[0] for b in BAD])
def test_bad_config_fails_before_training(dqn_cfg, tmp_path, overrides, named, allowed):
    cfg = dqn_cfg(*overrides.split())
    with pytest.raises(ValueError) as err:
        train(cfg, make_agent, action="discrete")
    message = str(err.value)
    assert named in message and allowed in message, message
    assert not (tmp_path / "run").exists(), "a run folder was created before the config was checked"
