"""A time-limit cut bootstraps; a terminal state does not."""

import torch
from tensordict import TensorDict

from chapter_trl.algos.dqn import make_loss, make_model
from chapter_trl.envs import make_env
from chapter_trl.envs.tasks import get_task


def test_time_limit_is_truncation_not_termination():
    env = make_env(get_task("MountainCar-v0"), seed=0)
    rollout = env.rollout(250, break_when_any_done=True)  # random actions never reach the flag
    assert rollout.shape[0] == 200
    last = rollout[-1]["next"]
    assert last["truncated"].item() and last["done"].item()
    assert not last["terminated"].item()


def test_dqn_target_bootstraps_on_truncation_only(dqn_cfg):
    cfg = dqn_cfg("loss.gamma=0.9")
    env = make_env(get_task("CartPole-v1"), seed=0)
    actor = make_model(cfg, env)
    loss = make_loss(cfg, actor)
    # Q(s, a) = 2 everywhere, for the online and the target network alike
    for params in (loss.value_network_params, loss.target_value_network_params):
        keys = sorted(params.keys(True, True))
        for key in keys:
            params[key].data.zero_()
        params[[k for k in keys if k[-1] == "bias"][-1]].data.fill_(2.0)  # output layer
    obs = torch.zeros(3, 4)
    flags = torch.tensor(
        [[False, False], [True, False], [False, True]]
    )  # none, terminated, truncated
    batch = TensorDict(
        {
            "observation": obs,
            "action": torch.zeros(3, dtype=torch.long),
            "next": {
                "observation": obs,
                "reward": torch.ones(3, 1),
                "terminated": flags[:, :1],
                "truncated": flags[:, 1:],
                "done": flags.any(-1, keepdim=True),
            },
        },
        [3],
    )
    target = loss.value_estimator.value_estimate(
        batch, target_params=loss.target_value_network_params
    ).reshape(-1)
    torch.testing.assert_close(target, torch.tensor([1 + 0.9 * 2, 1.0, 1 + 0.9 * 2]))
