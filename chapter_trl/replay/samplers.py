"""Index samplers: uniform, prioritized (PER, proportional with an annealed beta, and rank-based),
and the CER wrapper."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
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


@dataclass(frozen=True)
class BetaSchedule:
    """PER's importance-sampling exponent, annealed linearly from ``start`` to ``final`` over
    ``steps`` calls to ``sample`` (one per update), as in Schaul et al. (2015); constant at
    ``start`` without ``steps``."""

    start: float
    final: float = 1.0
    steps: int | None = None

    def at(self, n_samples: int) -> float:
        if not self.steps:
            return self.start
        return self.start + min(1.0, n_samples / self.steps) * (self.final - self.start)


class AnnealedPrioritizedSampler(PrioritizedSampler):
    """TorchRL's PrioritizedSampler with beta following a ``BetaSchedule``.

    Priorities are stored as (p + eps)^alpha; pass p = |TD error| to ``update_priority``.
    Importance weights are TorchRL's: (N P(i))^-beta / max_j (N P(j))^-beta, j over the buffer.
    """

    def __init__(self, max_capacity: int, alpha: float, schedule: BetaSchedule, eps: float = 1e-6):
        super().__init__(max_capacity, alpha, schedule.start, eps=eps)
        self.schedule = schedule
        self._n_samples = 0

    def sample(self, storage: Storage, batch_size: int):
        out = super().sample(storage, batch_size)
        self._n_samples += 1
        self._beta = self.schedule.at(self._n_samples)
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


class RankPrioritizedSampler(Sampler):
    """Rank-based prioritized replay (Schaul et al. 2015, section 3.3), which TorchRL, SB3 and
    Tianshou do not have: P(i) = rank(i)^-alpha / sum_k k^-alpha, rank 1 = the largest |TD error|.

    The distribution over *ranks* depends only on the number of ranked entries n and alpha, so a
    draw is exact given the ranking: an inverse-CDF lookup in the precomputed cumulative mass
    (O(batch log n); the paper's equal-mass segments are not needed). The ranking is the
    approximation, as in the paper's approximately sorted heap: a full sort by priority every
    ``sort_every`` priority updates; transitions written since then are ranked first at once (they
    get the maximum priority seen, as in proportional PER), and a slot overwritten since then
    keeps its old entry too until the sort, which also runs once such duplicates pass 1% of n.
    Writes and draws are O(batch); the sort, O(n log n), is amortised over ``sort_every`` updates.

    Importance weights, normalised by the largest in the buffer (that of rank n):
    w_i = (n P(i))^-beta / max_j (n P(j))^-beta = (rank_i / n)^(alpha beta), beta following a
    ``BetaSchedule``. Draws use torch's global RNG, so a seeded run repeats.
    """

    def __init__(
        self,
        max_capacity: int,
        alpha: float,
        schedule: BetaSchedule,
        eps: float = 1e-6,
        sort_every: int = 1000,
    ):
        super().__init__()
        self._capacity, self._alpha, self.schedule = max_capacity, alpha, schedule
        self._beta = schedule.start
        self._eps, self.sort_every = eps, sort_every
        # cumulative rank mass: _cum[k] = sum_{r=1}^{k+1} r^-alpha (room for the duplicates)
        size = 2 * max_capacity + 64
        self._cum = np.cumsum(np.arange(1, size + 1, dtype=np.float64) ** -alpha)
        self._empty()

    def _empty(self) -> None:
        size = len(self._cum)
        self._priority = np.zeros(self._capacity)  # |TD error| + eps; only the order matters
        self._max_priority = 1.0
        self._entries = np.zeros(size, dtype=np.int64)  # slots, lowest rank first, top last
        self._n = 0  # entries in use (stored transitions + duplicates)
        self._present = np.zeros(self._capacity, dtype=bool)
        self._duplicates = 0
        self._n_samples = 0
        self._since_sort = 0

    @property
    def ranking(self) -> np.ndarray:
        """Storage slots by rank, rank 1 first (a slot overwritten since the last sort twice)."""
        return self._entries[: self._n][::-1]

    # --- writes: new transitions go to the top ------------------------------------------------
    def extend(self, index) -> None:
        new = torch.as_tensor(index).reshape(-1).numpy().astype(np.int64)
        self._priority[new] = self._max_priority
        self._duplicates += int(self._present[new].sum())
        self._present[new] = True
        if self._n + new.size > len(self._entries):
            self.sort()
        self._entries[self._n : self._n + new.size] = new
        self._n += new.size
        if self._duplicates > max(16, self._n // 100):
            self.sort()

    def add(self, index) -> None:
        self.extend(torch.as_tensor([index]))

    # --- sampling ------------------------------------------------------------------------------
    def sample(self, storage: Storage, batch_size: int):
        n = self._n
        if n == 0:
            raise RuntimeError("RankPrioritizedSampler: sampling from an empty buffer")
        u = torch.rand(batch_size, dtype=torch.float64).numpy() * self._cum[n - 1]
        ranks = np.minimum(np.searchsorted(self._cum[:n], u, side="right"), n - 1)  # 0-based
        index = torch.from_numpy(self._entries[n - 1 - ranks])
        weights = ((ranks + 1) / n) ** (self._alpha * self._beta)
        self._n_samples += 1
        self._beta = self.schedule.at(self._n_samples)
        return index, {"priority_weight": torch.from_numpy(weights).float()}

    def update_priority(self, index, priority, *, storage=None) -> None:
        index = torch.as_tensor(index).reshape(-1).numpy()
        priority = torch.as_tensor(priority, dtype=torch.float64).reshape(-1).abs().numpy()
        self._priority[index] = np.broadcast_to(priority, index.shape) + self._eps
        self._max_priority = max(self._max_priority, float(self._priority[index].max()))
        self._since_sort += 1
        if self._since_sort >= self.sort_every:
            self.sort()

    def sort(self) -> None:
        """Re-rank every stored transition by its current priority, once each (a tie keeps the
        higher of its places: new transitions stay above older ones of the same priority)."""
        ranking = self.ranking
        _, first = np.unique(ranking, return_index=True)
        unique = ranking[np.sort(first)]
        ranked = unique[np.argsort(-self._priority[unique], kind="stable")]
        self._entries[: ranked.size] = ranked[::-1]
        self._n, self._duplicates, self._since_sort = ranked.size, 0, 0

    # --- state ---------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "priority": torch.from_numpy(self._priority.copy()),
            "max_priority": self._max_priority,
            "entries": torch.from_numpy(self._entries[: self._n].copy()),
            "duplicates": self._duplicates,
            "n_samples": self._n_samples,
            "since_sort": self._since_sort,
            "beta": self._beta,
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._priority = state_dict["priority"].numpy().copy()
        self._max_priority = state_dict["max_priority"]
        entries = state_dict["entries"].numpy()
        self._n = entries.size
        self._entries[: self._n] = entries
        self._present[:] = False
        self._present[entries] = True
        self._duplicates = state_dict["duplicates"]
        self._n_samples = state_dict["n_samples"]
        self._since_sort = state_dict["since_sort"]
        self._beta = state_dict["beta"]

    def dumps(self, path) -> None:
        Path(path).mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), Path(path) / "rank_sampler.pt")

    def loads(self, path) -> None:
        self.load_state_dict(torch.load(Path(path) / "rank_sampler.pt"))

    def __repr__(self) -> str:
        return (
            f"RankPrioritizedSampler(capacity={self._capacity}, alpha={self._alpha}, "
            f"beta={self._beta}, sort_every={self.sort_every})"
        )
