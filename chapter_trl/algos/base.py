"""The agent interface the shared off-policy loop talks to."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.modules import MLP
from torchrl.objectives import LossModule


def policy_in_keys(env) -> list[str]:
    """What a policy reads: the observation, and on goal tasks the desired goal too. The goal is
    not baked into the stored observation, since HER changes it after storage."""
    keys = env.observation_spec.keys()
    return ["observation", "desired_goal"] if "desired_goal" in keys else ["observation"]


def policy_in_dim(env) -> int:
    return sum(env.observation_spec[k].shape[-1] for k in policy_in_keys(env))


class ConcatMLP(MLP):
    """TorchRL's MLP (which joins several inputs on the last dim), reading them as floats:
    BitFlip states are stored as int8."""

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return super().forward(*(x.float() for x in inputs))


def make_adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel: measured ~20% more updates/s than the default on CPU."""
    return torch.optim.Adam(params, lr=lr, fused=True)


@dataclass
class Agent:
    """What an algorithm hands to the loop: a policy to act with, a greedy one to evaluate, and
    ``update(batch)``. Everything algorithm-specific lives behind these names."""

    policy: TensorDictModuleBase  # exploring policy, run by the collector
    greedy: TensorDictModuleBase  # deterministic policy, run by the evaluator
    loss: LossModule
    optimizers: dict[str, torch.optim.Optimizer]
    target_updater: object
    max_grad_norm: float | None = None
    exploration: TensorDictModuleBase | None = None  # has .step(frames) to anneal its noise
    # loss term -> every how many updates it is optimised (TD3's delayed actor: loss_actor=2);
    # an optimizer keyed by a loss term steps only when that term is optimised
    loss_every: dict[str, int] = field(default_factory=dict)
    n_updates: int = field(default=0, init=False)

    def update(self, batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """One gradient step on ``batch``; returns (loss, |TD error| per sample).

        The loss module returns per-sample terms already multiplied by the PER importance weights
        ``w_i = (N P(i))^-beta / max_j (N P(j))^-beta`` when the batch carries them. We take
        ``mean(w_i * l_i)``, as Schaul et al. (2015) do. TorchRL's default reduction is
        ``sum(w_i * l_i) / sum(w_i)``, which re-normalises the weights per batch and so cancels part
        of the correction. Without PER, w_i = 1 and both reduce to the plain mean.
        """
        out = self.loss(batch)
        active = [
            k
            for k in out.keys()
            if k.startswith("loss") and self.n_updates % self.loss_every.get(k, 1) == 0
        ]
        loss = sum(out[k].mean() for k in active)
        for opt in self.optimizers.values():
            opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.max_grad_norm:
            torch.nn.utils.clip_grad_norm_(self.loss.parameters(), self.max_grad_norm)
        for name, opt in self.optimizers.items():
            if name in active:
                opt.step()
        self.target_updater.step()
        self.n_updates += 1
        # TorchRL's losses write the *squared* TD error; PER wants |delta|.
        td_abs = batch.get(self.loss.tensor_keys.priority).detach().sqrt().reshape(-1)
        return loss.detach(), td_abs

    def state_dict(self) -> dict:
        """Networks and their targets, exploration schedule, optimizers, target-update counter."""
        return {
            "loss": self.loss.state_dict(),
            "policy": self.policy.state_dict(),
            "optimizers": {k: opt.state_dict() for k, opt in self.optimizers.items()},
            # HardUpdate counts updates between copies; SoftUpdate keeps no state
            "target_updater": {"counter": getattr(self.target_updater, "counter", None)},
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.policy.load_state_dict(state["policy"])
        for k, opt in self.optimizers.items():
            opt.load_state_dict(state["optimizers"][k])
        if state["target_updater"]["counter"] is not None:
            self.target_updater.counter = state["target_updater"]["counter"]
        self.n_updates = state["n_updates"]

    def explore_step(self, frames: int) -> None:
        if self.exploration is not None:
            self.exploration.step(frames)

    def metrics(self) -> dict[str, float]:
        eps = getattr(self.exploration, "eps", None)
        return {} if eps is None else {"epsilon": float(eps)}
