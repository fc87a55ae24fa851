"""DQN factories: Q-network, epsilon-greedy exploration, TorchRL's DQNLoss, target updates."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictSequential
from torchrl.envs import EnvBase
from torchrl.modules import EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from chapter_trl.algos.base import Agent, ConcatMLP, make_adam, policy_in_dim, policy_in_keys


def make_model(cfg, env: EnvBase) -> QValueActor:
    """A Q-value actor over an MLP; actions are categorical indices. On goal tasks the MLP reads
    the observation and the desired goal, joined inside the network."""
    action_spec = env.action_spec
    in_keys = policy_in_keys(env)
    mlp = ConcatMLP(
        in_features=policy_in_dim(env),
        out_features=action_spec.space.n,
        num_cells=list(cfg.network.hidden),
        activation_class=torch.nn.ReLU,
    )
    return QValueActor(mlp, in_keys=in_keys, spec=action_spec)


def make_loss(cfg, actor: QValueActor) -> DQNLoss:
    """DQNLoss with a target network; per-sample output so the loop can apply PER weights.

    ``reduction="none"`` makes the loss return w_i * l_i (w_i = ``priority_weight`` when PER is
    on); the agent takes the mean, which is the paper's normalisation (see ``Agent.update``).
    """
    loss = DQNLoss(
        actor,
        loss_function=cfg.loss.loss_function,
        delay_value=True,
        double_dqn=cfg.loss.double_dqn,
        action_space=actor.spec,
        reduction="none",
    )
    loss.make_value_estimator(gamma=cfg.loss.gamma)
    return loss


def make_target_updater(cfg, loss: DQNLoss):
    if cfg.target.type == "hard":
        return HardUpdate(loss, value_network_update_interval=cfg.target.hard_every)
    return SoftUpdate(loss, tau=cfg.target.tau)


def make_agent(cfg, env: EnvBase) -> Agent:
    actor = make_model(cfg, env)
    explore = EGreedyModule(
        env.action_spec,
        eps_init=float(cfg.exploration.eps_init),
        eps_end=float(cfg.exploration.eps_end),
        annealing_num_steps=int(cfg.exploration.annealing_frames),
    )
    loss = make_loss(cfg, actor)
    return Agent(
        policy=TensorDictSequential(actor, explore),
        greedy=actor,
        loss=loss,
        optimizers={"loss": make_adam(loss.parameters(), cfg.optim.lr)},
        target_updater=make_target_updater(cfg, loss),
        max_grad_norm=cfg.optim.max_grad_norm,
        exploration=explore,
    )
