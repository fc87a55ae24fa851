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


class RunningNorm:
    """Running mean/std of an input, and (x - mean) / std clipped to +-clip (the HER paper's
    normaliser, which goal-conditioned DDPG needs on Fetch).

    Deliberately not an nn.Module buffer: TorchRL's losses swap parameters and buffers in and out
    of the networks (online vs target), and every copy must read the same current statistics.
    Updated from collected data by ``Agent.observe``; saved in ``Agent.state_dict``.
    """

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-2):
        self.count = torch.zeros(())
        self.mean = torch.zeros(dim)
        self.m2 = torch.zeros(dim)
        self.clip, self.eps = clip, eps

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Chan et al.'s parallel update of count, mean and sum of squared deviations."""
        x = x.reshape(-1, self.mean.numel()).float()
        n, mean = x.shape[0], x.mean(0)
        delta, total = mean - self.mean, self.count + n
        self.m2 += ((x - mean) ** 2).sum(0) + delta**2 * self.count * n / total
        self.mean += delta * n / total
        self.count = total

    @property
    def std(self) -> torch.Tensor:
        return (self.m2 / self.count.clamp_min(1) + self.eps**2).sqrt()

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / self.std).clamp(-self.clip, self.clip)

    def state_dict(self) -> dict:
        return {"count": self.count, "mean": self.mean, "m2": self.m2}

    def load_state_dict(self, state: dict) -> None:
        self.count, self.mean, self.m2 = (state[k].clone() for k in ("count", "mean", "m2"))


class ConcatMLP(MLP):
    """TorchRL's MLP (which joins several inputs on the last dim), reading them as floats
    (BitFlip states are stored as int8), optionally normalising the first ones."""

    def __init__(self, *args, norms: list[RunningNorm] = (), **kwargs):
        super().__init__(*args, **kwargs)
        self._norms = list(norms)  # plain attribute: not parameters, not buffers (see RunningNorm)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        inputs = [x.float() for x in inputs]
        for i, norm in enumerate(self._norms):
            inputs[i] = norm(inputs[i])
        return super().forward(*inputs)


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
    norms: dict[str, RunningNorm] = field(default_factory=dict)  # input key -> its normaliser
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
            "norms": {k: norm.state_dict() for k, norm in self.norms.items()},
        }

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.policy.load_state_dict(state["policy"])
        for k, opt in self.optimizers.items():
            opt.load_state_dict(state["optimizers"][k])
        if state["target_updater"]["counter"] is not None:
            self.target_updater.counter = state["target_updater"]["counter"]
        self.n_updates = state["n_updates"]
        for k, norm in self.norms.items():
            norm.load_state_dict(state["norms"][k])

    def observe(self, data: TensorDictBase) -> None:
        """Collected data, before it is learned from: updates the input normalisers. HER's
        relabelled goals are achieved goals, so the goal statistics come from those."""
        for key, norm in self.norms.items():
            norm.update(data.get("achieved_goal" if key == "desired_goal" else key))

    def explore_step(self, frames: int) -> None:
        if self.exploration is not None:
            self.exploration.step(frames)

    def metrics(self) -> dict[str, float]:
        eps = getattr(self.exploration, "eps", None)
        return {} if eps is None else {"epsilon": float(eps)}
