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

from chapter_trl.internals import (
    empty_sampler,
    min_tree,
    sampler_rng,
    set_sampler_rng,
    sum_tree,
    write_running_max_priority,
)
from chapter_trl.replay.config import WeightNorm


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


WEIGHT_NORMS = tuple(WeightNorm)
_EMPTY_STORAGE_ERROR = "Cannot sample from an empty storage."  # TorchRL samplers' words


def _refuse_multidimensional(storage, sampler) -> None:
    """CER's newest index and rank PER's ranking are of a flat storage; TorchRL's samplers also
    take [T, n_envs] storages, ours refuse them (write time-major data flattened instead)."""
    if storage is not None and getattr(storage, "ndim", 1) > 1:
        raise ValueError(
            f"{type(sampler).__name__} supports one-dimensional storages only; got a storage "
            f"of ndim={storage.ndim}, shape {tuple(storage.shape)} (extend with data flattened "
            "to one dimension, time-major for several envs)"
        )


_NO_INDEX = torch.zeros(0, dtype=torch.long)


def normalise_weights(weights: torch.Tensor, weight_norm: str) -> torch.Tensor:
    """PER's importance weights w_i = (N P(i))^-beta, given up to a constant factor that is the
    same for every index, normalised by ``weight_norm``:

    - ``batch``: by the largest weight of the sampled batch (Google's Dopamine), so the batch's
      largest weight is 1 and the update keeps its scale however spread the priorities are;
    - ``buffer``: by the largest weight in the whole buffer, that of its lowest-priority
      transition (TorchRL's and OpenAI Baselines' reading of the paper's "1 / max_i w_i"), which
      the caller has already applied: with many transitions near zero TD error every sampled
      weight is tiny (~1e-3 for |delta| ~ 0.1 once beta is near 1), a learning-rate collapse.
    """
    if weight_norm == "batch" and weights.numel():
        return weights / weights.max()
    return weights


def _check_weight_norm(weight_norm: str) -> None:
    if weight_norm not in WEIGHT_NORMS:
        raise ValueError(
            f"replay.weight_norm={weight_norm!r} is not allowed; it must be one of "
            f"{', '.join(WEIGHT_NORMS)}"
        )


class AnnealedPrioritizedSampler(PrioritizedSampler):
    """TorchRL's PrioritizedSampler with beta following a ``BetaSchedule`` and the importance
    weights normalised by ``weight_norm`` (``normalise_weights``).

    Priorities are stored as (p + eps)^alpha; pass p = |TD error| to ``update_priority``.
    Importance weights: TorchRL's (N P(i))^-beta / max_j (N P(j))^-beta, j over the buffer
    (``weight_norm="buffer"``), or over the sampled batch (``"batch"``).
    ``sample_with(storage, n, forced)`` draws n indices and appends ``forced`` ones (CER's newest)
    with the weights of their own priorities, as if drawn, under the same beta and norm.
    """

    def __init__(
        self,
        max_capacity: int,
        alpha: float,
        schedule: BetaSchedule,
        eps: float = 1e-6,
        weight_norm: str = "batch",
    ):
        _check_weight_norm(weight_norm)
        super().__init__(max_capacity, alpha, schedule.start, eps=eps)
        self.schedule = schedule
        self.weight_norm = weight_norm
        self._n_samples = 0

    def sample(self, storage: Storage, batch_size: int):
        return self.sample_with(storage, batch_size, _NO_INDEX)

    def sample_with(self, storage: Storage, n_draw: int, forced: torch.Tensor):
        """``n_draw`` indices drawn by priority, then ``forced``; weights for all of them. Over a
        storage of ``ndim > 1`` the index is TorchRL's, one tensor a dimension (nothing forced:
        CER refuses such storages)."""
        if n_draw > 0:
            index, info = super().sample(storage, n_draw)
            weight = info["priority_weight"].reshape(-1)
            if isinstance(index, tuple) and not forced.numel():  # a storage of ndim > 1
                self._n_samples += 1
                self.beta = self.schedule.at(self._n_samples)
                return index, {"priority_weight": normalise_weights(weight, self.weight_norm)}
            index = index.reshape(-1)
        else:
            index, weight = _NO_INDEX, torch.zeros(0)
        if forced.numel():
            weight = torch.cat([weight, buffer_normalised_weights(self, storage, forced)])
            index = torch.cat([index, forced])
        self._n_samples += 1
        self.beta = self.schedule.at(self._n_samples)
        return index, {"priority_weight": normalise_weights(weight, self.weight_norm)}

    def mark_update(self, index, *, storage=None) -> None:
        """TorchRL's (``update_priority(index, default_priority)``: the slots just written take
        the largest priority so far), by its two tree writes alone where that is all it does
        (``internals.write_running_max_priority``). Why: the general path costs ~30 us a write, a
        tenth of a PER step on a 1e4 buffer, nearly all of it checks a write of new slots does
        not need."""
        if not write_running_max_priority(self, index, storage):
            super().mark_update(index, storage=storage)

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


def buffer_normalised_weights(
    sampler: PrioritizedSampler, storage: Storage, index: torch.Tensor
) -> torch.Tensor:
    """The weights a TorchRL ``PrioritizedSampler`` gives ``index`` when it draws them (its
    formula: (p_i / p_min)^-beta, p the stored (|delta| + eps)^alpha, p_min the buffer's), at its
    current beta: for indices put in a batch without being drawn (CER's newest)."""
    p_min = min_tree(sampler).query(0, len(storage))
    p = torch.as_tensor(sum_tree(sampler)[index]).reshape(-1)
    return torch.pow(p / p_min, -sampler.beta)


class CombinedSampler(Sampler):
    """Combined experience replay (Zhang & Sutton, 2017): every batch holds the newest transitions.

    Draws ``batch_size - n_latest`` indices from ``base`` (uniform or prioritized) and appends the
    ``n_latest`` most recently written indices. With several envs, write time-major so that the
    last ``n_envs`` indices are the newest transition of each env, and set ``n_latest = n_envs``.

    Under PER each forced transition gets the importance weight of its own priority, as if it
    had been drawn, under the base sampler's beta and normalisation (``sample_with``): a constant
    1.0 beside the drawn ones' weights would make the newest transition most of the loss when
    those are small (the one forced item was ~99% of CartPole's weighted loss under buffer norm).
    Priority updates (and the writer's max-priority marks for new items) go to ``base`` for every
    index, forced ones included.

    Over a prioritized base, ``CombinedSampler(base)`` is a ``PrioritizedCombinedSampler``,
    which TorchRL's buffers take for a ``PrioritizedSampler`` (their priority updates from a
    TensorDict, ``update_tensordict_priority``, check that type and would do nothing for it).
    """

    def __new__(cls, base: Sampler | None = None, n_latest: int = 1):
        if cls is CombinedSampler and isinstance(base, PrioritizedSampler):
            cls = PrioritizedCombinedSampler
        return super().__new__(cls)

    def __init__(self, base: Sampler, n_latest: int = 1):
        if n_latest < 1:
            raise ValueError(f"n_latest={n_latest!r} is not allowed; it must be >= 1")
        self.base = base
        self.n_latest = n_latest
        self._latest = torch.zeros(0, dtype=torch.long)
        self._initialised = False  # a prioritized base holds the storage's priorities

    # --- what CER adds -------------------------------------------------------------------------
    def sample(self, storage: Storage, batch_size: int):
        _refuse_multidimensional(storage, self)
        if _torchrls_per(self.base) and not self._initialised:
            # TorchRL's buffer gives a filled storage default priorities only when its sampler
            # is a PrioritizedSampler itself: do it for the one inside
            if len(storage) and sum_tree(self.base).query(0, len(storage)) <= 0:
                self.base.mark_update(torch.arange(len(storage)), storage=storage)
            self._initialised = True
        forced = self._latest[-self.n_latest :]
        n_draw = batch_size - forced.numel()
        if hasattr(self.base, "sample_with"):  # our PER samplers: one beta, one norm for all
            return self.base.sample_with(storage, n_draw, forced)
        index, info = self.base.sample(storage, n_draw) if n_draw > 0 else (_NO_INDEX, {})
        weight = info.get("priority_weight")
        if weight is not None:
            if not _torchrls_per(self.base):
                raise TypeError(
                    f"CombinedSampler cannot weight its forced transitions under {self.base!r}: "
                    "it returns importance weights but is not a PrioritizedSampler"
                )
            forced_weight = buffer_normalised_weights(self.base, storage, forced)
            info["priority_weight"] = torch.cat([weight.reshape(-1), forced_weight])
        return torch.cat([index.reshape(-1), forced]), info

    @property
    def ran_out(self) -> bool:  # a without-replacement base ends ``for batch in rb``
        return getattr(self.base, "ran_out", False)

    @ran_out.setter
    def ran_out(self, value: bool) -> None:  # TorchRL's buffer resets it to start a new pass
        if hasattr(self.base, "ran_out"):
            self.base.ran_out = value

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
    def _rng(self):  # a hook: TorchRL's buffer sets its sampler's generator (internals.HOOKS)
        return sampler_rng(self.base)

    @_rng.setter
    def _rng(self, value):
        set_sampler_rng(self.base, value)

    def __getattr__(self, name):  # alpha, beta, reduction, ... of a prioritized base
        if name == "base":
            raise AttributeError(name)
        return getattr(self.base, name)

    def state_dict(self) -> dict[str, Any]:
        return {"base": self.base.state_dict(), "latest": self._latest.clone()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.base.load_state_dict(state_dict["base"])
        self._latest = state_dict["latest"].clone()

    def _empty(self) -> None:  # a hook: TorchRL's rb.empty() calls it
        empty_sampler(self.base)
        self._latest = torch.zeros(0, dtype=torch.long)
        self._initialised = False

    def dumps(self, path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        self.base.dumps(path / "base")
        torch.save(self._latest, path / "latest.pt")

    def loads(self, path) -> None:
        path = Path(path)
        self.base.loads(path / "base")
        self._latest = torch.load(path / "latest.pt", weights_only=True)

    def __repr__(self) -> str:
        return f"CombinedSampler(base={self.base!r}, n_latest={self.n_latest})"


class PrioritizedCombinedSampler(CombinedSampler):
    """CER over a prioritized base (what ``CombinedSampler(base)`` makes of one): a
    ``PrioritizedSampler`` to TorchRL (registered below), so that its buffers' priority updates
    from a TensorDict reach the base, where they would silently do nothing for a wrapper."""


def _torchrls_per(sampler) -> bool:
    """Whether ``sampler`` is TorchRL's ``PrioritizedSampler`` implementation (sum and min
    trees), not one only registered as one, as ours are."""
    return PrioritizedSampler in type(sampler).__mro__


def _rank_mass(size: int, alpha: float) -> np.ndarray:
    """Cumulative rank mass: element k is sum_{r=1}^{k+1} r^-alpha."""
    return np.cumsum(np.arange(1, size + 1, dtype=np.float64) ** -alpha)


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

    Importance weights w_i = (n P(i))^-beta, beta following a ``BetaSchedule``, normalised by
    ``weight_norm`` (``normalise_weights``): by the largest in the buffer (that of rank n),
    w_i = (rank_i / n)^(alpha beta); or by the largest in the sampled batch. Forced indices
    (``sample_with``, CER's newest) get the weight of their current rank. Draws use the buffer's
    generator (``ReplayBuffer(generator=...)``), torch's global RNG without one, so a seeded run
    repeats.
    """

    def __init__(
        self,
        max_capacity: int,
        alpha: float,
        schedule: BetaSchedule,
        eps: float = 1e-6,
        sort_every: int = 1000,
        weight_norm: str = "batch",
    ):
        _check_weight_norm(weight_norm)
        super().__init__()
        self.weight_norm = weight_norm
        self.reduction = "max"  # TorchRL's buffers reduce a transition's priorities with it
        self._capacity, self._alpha, self.schedule = max_capacity, alpha, schedule
        self._beta = schedule.start
        self._eps, self.sort_every = eps, sort_every
        # cumulative rank mass: _cum[k] = sum_{r=1}^{k+1} r^-alpha (room for the duplicates)
        size = 2 * max_capacity + 64
        self._cum = _rank_mass(size, alpha)
        self._empty()

    def _empty(self) -> None:
        size = len(self._cum)
        self._priority = np.zeros(self._capacity)  # |TD error| + eps; only the order matters
        self._max_priority = 1.0
        self._entries = np.zeros(size, dtype=np.int64)  # slots, lowest rank first, top last
        self._n = 0  # entries in use (stored transitions + duplicates)
        self._present = np.zeros(self._capacity, dtype=bool)
        self._position = np.zeros(self._capacity, dtype=np.int64)  # a slot's newest entry
        self._duplicates = 0
        self._n_samples = 0
        self._since_sort = 0

    @property
    def default_priority(self) -> float:
        """What a transition is written with, the largest priority seen (TorchRL's buffers read
        it for a storage that held data before them)."""
        return self._max_priority

    @property
    def ranking(self) -> np.ndarray:
        """Storage slots by rank, rank 1 first (a slot overwritten since the last sort twice)."""
        return self._entries[: self._n][::-1]

    # --- writes: new transitions go to the top ------------------------------------------------
    def mark_update(self, index, *, storage=None) -> None:
        """Slots (over)written: ranked first at once. TorchRL's writers call this on every buffer
        attached to the storage (a second buffer sharing it included), before the writing
        buffer's own ``extend``, which then has nothing left to do."""
        _refuse_multidimensional(storage, self)
        new = torch.as_tensor(index).reshape(-1).numpy().astype(np.int64)
        self._priority[new] = self._max_priority
        self._duplicates += int(self._present[new].sum())
        self._present[new] = True
        if self._n + new.size > len(self._entries):
            self.sort()
        self._entries[self._n : self._n + new.size] = new
        self._position[new] = np.arange(self._n, self._n + new.size)
        self._n += new.size
        if self._duplicates > max(16, self._n // 100):
            self.sort()

    def extend(self, index) -> None:  # the writer's mark_update has ranked them
        return None

    def add(self, index) -> None:
        return None

    # --- sampling ------------------------------------------------------------------------------
    def sample(self, storage: Storage, batch_size: int):
        return self.sample_with(storage, batch_size, _NO_INDEX)

    def sample_with(self, storage: Storage, n_draw: int, forced: torch.Tensor):
        """``n_draw`` indices drawn by rank, then ``forced``; weights for all of them."""
        _refuse_multidimensional(storage, self)
        if self._n == 0 and len(storage):  # a storage filled before this sampler was made
            self.mark_update(torch.arange(len(storage)))
        n = self._n
        if n == 0:
            raise RuntimeError(_EMPTY_STORAGE_ERROR)
        u = torch.rand(max(n_draw, 0), dtype=torch.float64, generator=self._rng).numpy()
        u *= self._cum[n - 1]
        ranks = np.minimum(np.searchsorted(self._cum[:n], u, side="right"), n - 1)  # 0-based
        index = torch.from_numpy(self._entries[n - 1 - ranks])
        if forced.numel():
            forced_ranks = n - 1 - self._position[forced.numpy()]
            ranks = np.concatenate([ranks, forced_ranks])
            index = torch.cat([index, forced])
        weights = torch.from_numpy(((ranks + 1) / n) ** (self._alpha * self._beta)).float()
        self._n_samples += 1
        self._beta = self.schedule.at(self._n_samples)
        return index, {"priority_weight": normalise_weights(weights, self.weight_norm)}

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
        self._position[ranked[::-1]] = np.arange(ranked.size)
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
            "alpha": self._alpha,
            "eps": self._eps,
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._priority = state_dict["priority"].numpy().copy()
        self._max_priority = state_dict["max_priority"]
        entries = state_dict["entries"].numpy()
        self._n = entries.size
        self._entries[: self._n] = entries
        self._present[:] = False
        self._present[entries] = True
        self._position[entries] = np.arange(entries.size)  # the later entry of a slot wins
        self._duplicates = state_dict["duplicates"]
        self._n_samples = state_dict["n_samples"]
        self._since_sort = state_dict["since_sort"]
        self._beta = state_dict["beta"]
        self._eps = state_dict.get("eps", self._eps)
        alpha = state_dict.get("alpha", self._alpha)  # checkpoints before alpha was saved
        if alpha != self._alpha:
            self._alpha = alpha
            self._cum = _rank_mass(len(self._cum), alpha)

    def dumps(self, path) -> None:
        Path(path).mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), Path(path) / "rank_sampler.pt")

    def loads(self, path) -> None:
        self.load_state_dict(torch.load(Path(path) / "rank_sampler.pt", weights_only=True))

    def __repr__(self) -> str:
        return (
            f"RankPrioritizedSampler(capacity={self._capacity}, alpha={self._alpha}, "
            f"beta={self._beta}, sort_every={self.sort_every}, weight_norm={self.weight_norm})"
        )


# ours that sample by priority are PrioritizedSamplers to TorchRL, whose buffers check that type
# before a priority update from a TensorDict (``update_tensordict_priority``), a default
# priority for a storage that holds data, and whether a trainer can take them
PrioritizedSampler.register(RankPrioritizedSampler)
PrioritizedSampler.register(PrioritizedCombinedSampler)
