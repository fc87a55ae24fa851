"""Index samplers: uniform, prioritized with an annealed beta (PER), and the CER wrapper."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from torchrl.data import PrioritizedSampler, RandomSampler
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage


class UniformSampler(RandomSampler):
    """TorchRL's RandomSampler that accepts (and ignores) priority updates.

    The loop sends |TD error| to ``rb.update_priority`` whatever the strategy; uniform sampling
    has no priorities, so this is a no-op instead of TorchRL's warning on every update.
    """

    def update_priority(self, index, priority, *, storage=None) -> None:
        return None


class AnnealedPrioritizedSampler(PrioritizedSampler):
    """TorchRL's PrioritizedSampler with beta annealed linearly from ``beta`` to ``beta_final``
    over ``beta_steps`` calls to ``sample`` (one per update), as in Schaul et al. (2015).

    Priorities are stored as (p + eps)^alpha; pass p = |TD error| to ``update_priority``.
    Importance weights are TorchRL's: (N P(i))^-beta / max_j (N P(j))^-beta, j over the buffer.
    """

    def __init__(
        self,
        max_capacity: int,
        alpha: float,
        beta: float,
        beta_final: float = 1.0,
        beta_steps: int | None = None,
        eps: float = 1e-6,
    ):
        super().__init__(max_capacity, alpha, beta, eps=eps)
        self._beta0 = beta
        self._beta_final = beta_final
        self._beta_steps = beta_steps
        self._n_samples = 0

    def sample(self, storage: Storage, batch_size: int):
        out = super().sample(storage, batch_size)
        self._n_samples += 1
        if self._beta_steps:
            frac = min(1.0, self._n_samples / self._beta_steps)
            self._beta = self._beta0 + frac * (self._beta_final - self._beta0)
        return out

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "_n_samples": self._n_samples}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        state_dict = dict(state_dict)
        self._n_samples = state_dict.pop("_n_samples", 0)
        super().load_state_dict(state_dict)

    def dumps(self, path) -> None:
        super().dumps(path)
        (Path(path) / "annealing.json").write_text(json.dumps({"n_samples": self._n_samples}))

    def loads(self, path) -> None:
        super().loads(path)
        self._n_samples = json.loads((Path(path) / "annealing.json").read_text())["n_samples"]


class CombinedSampler(Sampler):
    """Combined experience replay (Zhang & Sutton, 2017): every batch holds the newest transitions.

    Draws ``batch_size - n_latest`` indices from ``base`` (uniform or prioritized) and appends the
    ``n_latest`` most recently written indices. With several envs, write time-major so that the
    last ``n_envs`` indices are the newest transition of each env, and set ``n_latest = n_envs``.

    Under PER the forced transitions get importance weight 1.0: they are not drawn from the
    priority distribution, so there is no sampling bias to correct. Priority updates (and the
    writer's max-priority marks for new items) go to ``base`` for every index, forced ones included.

    TorchRL's ``TensorDictReplayBuffer.update_tensordict_priority`` checks
    ``isinstance(sampler, PrioritizedSampler)`` and silently does nothing for a wrapper; use
    ``rb.update_priority(index, priority)``, which reaches this class.
    """

    def __init__(self, base: Sampler, n_latest: int = 1):
        if n_latest < 1:
            raise ValueError(f"n_latest={n_latest!r} is not allowed; it must be >= 1")
        self.base = base
        self.n_latest = n_latest
        self._latest = torch.zeros(0, dtype=torch.long)
        self._ones = torch.ones(n_latest)  # importance weight of the forced items

    # --- what CER adds -------------------------------------------------------------------------
    def sample(self, storage: Storage, batch_size: int):
        forced = self._latest[-self.n_latest :]
        index, info = self.base.sample(storage, batch_size - forced.numel())
        index = torch.cat([index.reshape(-1), forced])
        weight = info.get("priority_weight")
        if weight is not None:
            info["priority_weight"] = torch.cat([weight, self._ones[: forced.numel()]])
        return index, info

    def extend(self, index: torch.Tensor) -> None:
        self.base.extend(index)
        index = torch.as_tensor(index).reshape(-1)
        if index.numel() >= self.n_latest:
            self._latest = index[-self.n_latest :].clone()
        else:
            self._latest = torch.cat([self._latest, index])[-self.n_latest :]

    def add(self, index: int) -> None:
        self.base.add(index)
        self._latest = torch.cat([self._latest, torch.as_tensor([index])])[-self.n_latest :]

    # --- everything else is the base sampler's -----------------------------------------------
    def update_priority(self, index, priority, *, storage=None):
        return self.base.update_priority(index, priority, storage=storage)

    def mark_update(self, index, *, storage=None) -> None:
        self.base.mark_update(index, storage=storage)

    @property
    def default_priority(self):
        return self.base.default_priority

    @property
    def _rng(self):
        return self.base._rng

    @_rng.setter
    def _rng(self, value):
        self.base._rng = value

    def __getattr__(self, name):  # alpha, beta, reduction, ... of a prioritized base
        if name == "base":
            raise AttributeError(name)
        return getattr(self.base, name)

    def state_dict(self) -> dict[str, Any]:
        return {"base": self.base.state_dict(), "latest": self._latest.clone()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.base.load_state_dict(state_dict["base"])
        self._latest = state_dict["latest"].clone()

    def _empty(self) -> None:
        self.base._empty()
        self._latest = torch.zeros(0, dtype=torch.long)

    def dumps(self, path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        self.base.dumps(path / "base")
        torch.save(self._latest, path / "latest.pt")

    def loads(self, path) -> None:
        path = Path(path)
        self.base.loads(path / "base")
        self._latest = torch.load(path / "latest.pt")

    def __repr__(self) -> str:
        return f"CombinedSampler(base={self.base!r}, n_latest={self.n_latest})"
