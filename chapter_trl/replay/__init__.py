"""Replay strategies as TorchRL parts, and the factory that turns a strategy word into a buffer.

A strategy is a set of letters: C (combined experience replay, a sampler wrapper), P (prioritized
replay, the base sampler), H (hindsight relabelling, the buffer's sample-time relabelling).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from enum import StrEnum
from typing import Any

import torch
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers import Sampler
from torchrl.envs.transforms import Transform

from chapter_trl.envs.tasks import GOAL_TASK_EXAMPLES
from chapter_trl.errors import ConfigError, require
from chapter_trl.replay.buffer import ReplayBuffer
from chapter_trl.replay.samplers import (
    AnnealedPrioritizedSampler,
    BetaSchedule,
    CombinedSampler,
    RankPrioritizedSampler,
    UniformSampler,
    WeightNorm,
)
from chapter_trl.replay.storage import GatherMemmapStorage, GatherTensorStorage
from chapter_trl.strategies import SEED_NAMES, STRATEGIES, parse_strategy  # noqa: F401 (the API)


class HerStrategy(StrEnum):
    """Where HER's new goals come from (the HER paper's names)."""

    future = "future"
    final = "final"
    episode = "episode"
    random = "random"


class HerMode(StrEnum):
    """When HER relabels: when a batch is sampled, or by storing relabelled copies."""

    sample = "sample"
    store = "store"


class Prioritization(StrEnum):
    """PER's variant (Schaul et al. 2015, section 3.3)."""

    proportional = "proportional"
    rank = "rank"


class Storage(StrEnum):
    """TorchRL's storage: in memory or memory-mapped files."""

    tensor = "tensor"
    memmap = "memmap"


HER_STRATEGIES, HER_MODES = tuple(HerStrategy), tuple(HerMode)
PRIORITIZATIONS, STORAGES = tuple(Prioritization), tuple(Storage)
# the replay keys whose type the yaml default cannot say (chapter_trl/schema.py)
CONFIG_TYPES = {
    "replay.storage": Storage,
    "replay.prioritization": Prioritization,
    "replay.weight_norm": WeightNorm,
    "replay.her_strategy": HerStrategy,
    "replay.her_mode": HerMode,
    "replay.beta_steps": int | None,
    "replay.sampler": Any | None,  # a {_target_: ...} spec
    "replay.transforms": list[Any],
}


def make_replay_buffer(
    strategy: str,
    capacity: int,
    batch_size: int,
    *,
    alpha: float = 0.6,
    beta: float = 0.4,
    beta_final: float = 1.0,
    beta_steps: int | None = None,
    eps: float = 1e-6,
    prioritization: str = "proportional",
    weight_norm: str = "batch",
    n_latest: int = 1,
    her_strategy: str = "future",
    her_k: float = 4,
    her_mode: str = "sample",
    goal_task=None,
    n_envs: int = 1,
    storage: str = "tensor",
    device: str = "cpu",
    generator: torch.Generator | None = None,
    sampler: Sampler | None = None,
    transforms: Sequence[Transform] = (),
) -> TensorDictReplayBuffer:
    """A TorchRL ``TensorDictReplayBuffer`` for ``strategy``.

    ``rb.extend(td)`` writes; ``rb.sample()`` returns a batch with ``"index"`` (and
    ``"priority_weight"`` under PER); ``rb.update_priority(index, |td_error|)`` sets priorities for
    every strategy with a P (a no-op otherwise). Every bad value raises ``ConfigError`` (a
    ValueError) naming it.
    With ``n_envs`` > 1, extend with time-major data ([T, n_envs] flattened); HER needs it to
    find episodes, and CER with ``n_latest=n_envs`` then forces the newest step of each env.

    ``prioritization``: PER's ``proportional`` (TorchRL's sum tree) or ``rank`` variant.
    ``weight_norm``: PER's importance weights normalised by their largest in the sampled ``batch``
    (Dopamine) or in the whole ``buffer`` (TorchRL); see ``samplers.normalise_weights``.
    ``generator``: TorchRL's, the buffer's own RNG for every draw (indices, PER's, HER's goals);
    torch's global RNG without one.
    ``sampler``: a TorchRL ``Sampler`` in place of the strategy's base sampler (uniform); CER
    still wraps it, and ``update_priority`` reaches it. Refused with a ``p`` strategy, whose base
    sampler is PER's. ``transforms``: TorchRL ``Transform``s applied in order to every sampled
    batch, after HER's relabelling.
    """
    letters = parse_strategy(strategy)
    _check_storage(capacity, batch_size, storage)
    _check_user_parts(strategy, letters, sampler, transforms)
    if "p" in letters:
        sampler = _per_sampler(
            capacity, alpha, beta, beta_final, beta_steps, eps, prioritization, weight_norm
        )
    elif sampler is None:
        sampler = UniformSampler()
    if "c" in letters:
        require(
            1 <= n_latest < batch_size,
            "replay.n_latest",
            n_latest,
            f"in [1, batch_size={batch_size})",
        )
        sampler = CombinedSampler(sampler, n_latest)
    storage_cls = GatherTensorStorage if storage == "tensor" else GatherMemmapStorage
    kwargs = {
        "storage": storage_cls(capacity, device=device),
        "sampler": sampler,
        "batch_size": batch_size,
        "priority_key": "td_error",
        "generator": generator,
    }
    if "h" not in letters:
        rb = ReplayBuffer(**kwargs)
    else:
        rb = _her_buffer(strategy, her_strategy, her_k, her_mode, goal_task, n_envs, kwargs)
    for transform in transforms:  # a sample-time HER buffer runs them after its relabelling
        rb.append_transform(transform)
    return rb


def _check_storage(capacity: int, batch_size: int, storage: str) -> None:
    require(capacity > 0, "replay.capacity", capacity, "a positive integer")
    require(
        0 < batch_size <= capacity,
        "replay.batch_size",
        batch_size,
        f"in [1, replay.capacity={capacity}]",
    )
    require(storage in STORAGES, "replay.storage", storage, f"one of {', '.join(STORAGES)}")


def _check_user_parts(strategy: str, letters, sampler, transforms) -> None:
    """A user's sampler (a TorchRL ``Sampler``, and not beside PER's) and transforms."""
    if sampler is not None:
        require(
            isinstance(sampler, Sampler),
            "replay.sampler",
            sampler,
            "a torchrl.data.replay_buffers.Sampler (or null)",
        )
        require(
            "p" not in letters,
            "replay.sampler",
            sampler,
            f"null with replay.strategy={strategy!r}: P brings PER's sampler; drop the p or the "
            "sampler",
        )
    for i, transform in enumerate(transforms):
        require(
            isinstance(transform, Transform),
            f"replay.transforms[{i}]",
            transform,
            "a torchrl.envs.transforms.Transform",
        )


def _per_sampler(
    capacity, alpha, beta, beta_final, beta_steps, eps, prioritization, weight_norm
) -> Sampler:
    """PER's sampler, proportional or rank, its values checked."""
    require(alpha >= 0, "replay.alpha", alpha, ">= 0")
    for key, value in (("replay.beta", beta), ("replay.beta_final", beta_final)):
        require(0 <= value <= 1, key, value, "in [0, 1]")
    require(eps > 0, "replay.eps", eps, "> 0")
    require(
        beta_steps is None or beta_steps >= 1,
        "replay.beta_steps",
        beta_steps,
        "None (anneal over the run's updates) or >= 1",
    )
    require(
        prioritization in PRIORITIZATIONS,
        "replay.prioritization",
        prioritization,
        f"one of {', '.join(PRIORITIZATIONS)}",
    )
    per = AnnealedPrioritizedSampler if prioritization == "proportional" else RankPrioritizedSampler
    schedule = BetaSchedule(beta, beta_final, beta_steps)
    return per(capacity, alpha, schedule, eps=eps, weight_norm=weight_norm)


def _her_buffer(strategy, her_strategy, her_k, her_mode, goal_task, n_envs, kwargs):
    """HER's buffer (sample-time or store-mode relabelling), its values checked."""
    from chapter_trl.replay.her import HindsightReplayBuffer, HindsightStoreReplayBuffer

    require(
        her_strategy in HER_STRATEGIES,
        "replay.her_strategy",
        her_strategy,
        f"one of {', '.join(HER_STRATEGIES)}",
    )
    require(math.isfinite(her_k) and her_k >= 0, "replay.her_k", her_k, "finite and >= 0")
    require(her_mode in HER_MODES, "replay.her_mode", her_mode, f"one of {', '.join(HER_MODES)}")
    if goal_task is None or not hasattr(goal_task, "compute_reward"):
        raise ConfigError(
            f"replay.strategy={strategy!r} uses HER, which needs a goal task (its goal_task has "
            f"compute_reward/compute_terminated; got {goal_task!r}): a task with goals, one of "
            f"{', '.join(GOAL_TASK_EXAMPLES)}"
        )
    buffer_cls = HindsightReplayBuffer if her_mode == "sample" else HindsightStoreReplayBuffer
    return buffer_cls(goal_task=goal_task, strategy=her_strategy, k=her_k, n_envs=n_envs, **kwargs)


def batch_metrics(batch) -> dict[str, float]:
    """What a sampled batch says about the replay: under PER the mean and smallest importance
    weight (``is_weight_mean``, ``is_weight_min``), so a collapse of the weights (the update
    shrunk 100-1000x) shows in every P run's logs; nothing for the other strategies."""
    weight = batch.get("priority_weight", None)
    if weight is None:
        return {}
    return {"is_weight_mean": float(weight.mean()), "is_weight_min": float(weight.min())}


def end_episodes(rb: TensorDictReplayBuffer, envs) -> None:
    """Tell ``rb`` that the running episodes of ``envs`` ended at their latest stored step (the
    collector restarted them on resume). Only HER keeps episodes; other buffers need nothing."""
    if envs and hasattr(rb, "end_episodes"):
        rb.end_episodes(envs)


def buffer_state_dict(rb: TensorDictReplayBuffer) -> dict:
    """``rb.state_dict()`` with only the filled rows of the storage: TorchRL saves the whole
    preallocated storage (a 1e6-slot BitFlip buffer is ~440 MB however little of it is used).
    ``load_buffer_state_dict`` pads it back. A full (wrapped) buffer is saved as it is."""
    state = rb.state_dict()
    storage = state["_storage"]
    rows, capacity = storage["_len"], rb.storage.max_size
    if not isinstance(storage["_storage"], dict) or rows >= capacity:
        return state
    filled = _rows(storage["_storage"], lambda v: _filled(v, rows, capacity), rows)
    return {**state, "_storage": {**storage, "_storage": filled, "_capacity": capacity}}


def load_buffer_state_dict(rb: TensorDictReplayBuffer, state: dict) -> None:
    """Load a ``buffer_state_dict`` (or a plain ``state_dict``) into ``rb``."""
    storage = state["_storage"]
    if "_capacity" in storage:
        capacity, rows = storage["_capacity"], storage["_len"]
        padded = _rows(storage["_storage"], lambda v: _padded(v, rows, capacity), capacity)
        storage = {k: v for k, v in storage.items() if k != "_capacity"} | {"_storage": padded}
        state = {**state, "_storage": storage}
    rb.load_state_dict(state)


def _rows(flat: dict, change, length: int) -> OrderedDict:
    """A TensorDict's flat state dict with ``change`` applied to each entry and the batch size
    in its ``_metadata`` (which TensorDict reads it from) set to ``length``."""
    out = OrderedDict((k, change(v)) for k, v in flat.items())
    out._metadata = OrderedDict(
        (k, {**m, "batch_size": torch.Size([length, *m["batch_size"][1:]])})
        for k, m in getattr(flat, "_metadata", {}).items()
    )
    return out


def _filled(value, rows: int, capacity: int):
    # clone: torch.save of a view writes the whole tensor it views
    if isinstance(value, torch.Tensor) and value.ndim and value.shape[0] == capacity:
        return value[:rows].clone()
    return value


def _padded(value, rows: int, capacity: int):
    if isinstance(value, torch.Tensor) and value.ndim and value.shape[0] == rows:
        full = value.new_zeros((capacity, *value.shape[1:]))
        full[:rows] = value
        return full
    return value
