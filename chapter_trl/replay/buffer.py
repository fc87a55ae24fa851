"""The buffer every strategy returns: TorchRL's ``TensorDictReplayBuffer``, with its priority
update from a TensorDict reaching our PER samplers too, and a shorter ``sample`` where none of
TorchRL's sampling services is in use."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase, is_tensor_collection, is_tensorclass
from tensordict.utils import expand_as_right
from torchrl.data import PrioritizedSampler, TensorDictReplayBuffer
from torchrl.data.replay_buffers.utils import _to_torch

from chapter_trl.replay.samplers import CombinedSampler, RankPrioritizedSampler
from chapter_trl.replay.storage import FastGet


def takes_priorities(sampler) -> bool:
    """Whether ``sampler`` samples by priority: TorchRL's ``PrioritizedSampler``, rank PER, or
    CER around either."""
    if isinstance(sampler, CombinedSampler):
        return takes_priorities(sampler.base)
    return isinstance(sampler, PrioritizedSampler | RankPrioritizedSampler)


class ReplayBuffer(TensorDictReplayBuffer):
    """``TensorDictReplayBuffer`` whose ``update_tensordict_priority`` (what TorchRL's trainers
    and losses call) also updates ``RankPrioritizedSampler`` and ``CombinedSampler``: TorchRL's
    checks ``isinstance(sampler, PrioritizedSampler)`` and silently does nothing for them.

    ``sample()`` (the loop's call: the buffer's batch size, no info returned) takes a shorter path
    when nothing it skips is in use: TorchRL's goes through its prefetch, wait and service checks,
    sample units, generation tracking, pin-memory and transform hooks, which at DQN CartPole's
    batch of 64 cost ~50 of ~200 us a call (``benchmarks/breakdown.py``'s sample phase: 95-102
    against 76 us a frame, at 0.47 updates a frame). The short path draws from the sampler and
    gathers from the storage under the same locks, sets the same info entries and counts the
    call in ``stats()``, so the batch and every RNG draw are TorchRL's; any other call or buffer
    goes to TorchRL's.
    """

    def sample(self, batch_size=None, return_info=False, include_info=None, **kwargs):
        plain_call = batch_size is None and not return_info and include_info is None
        if plain_call and not kwargs and self._plain_sampling():
            return self._plain_sample()
        return super().sample(batch_size, return_info, include_info, **kwargs)

    def _plain_sampling(self) -> bool:
        """Whether ``sample()`` may take the short path: none of what it skips is in use."""
        storage = self._storage
        return (
            type(self)._sample is TensorDictReplayBuffer._sample  # HER's sample-time relabelling
            and self._batch_size is not None
            and not (self._delayed_init and not self.initialized)
            and not self._service_shutdown
            and not self._prefetch
            and self._sample_dependency is None
            and self._sample_unit is None
            and not self._writer.tracks_generations
            and not self._pin_memory
            and (self._transform is None or not len(self._transform))
            and isinstance(storage, FastGet)
            and storage.device == torch.device("cpu")
            and storage.ndim == 1
        )

    def _plain_sample(self) -> TensorDictBase:
        """TorchRL's ``_sample`` and ``sample`` for the plain case, step for step."""
        with self._replay_lock, self._write_lock:
            index, info = self._sampler.sample(self._storage, self._batch_size)
            info["index"] = index
            data = self._storage.get(index)
        self._increment_counter("_sample_call_count_value", 1)  # what ``stats()`` reports
        self._increment_counter("_sampled_item_count_value", torch.as_tensor(index).numel())
        if not isinstance(index, int):
            data = self._collate_fn(data)
        data = self._sampler._set_sample_names(data)
        if not is_tensor_collection(data):
            raise RuntimeError("Cannot include info in non-tensordict data")  # TorchRL's error
        if is_tensorclass(data):
            return data  # TorchRL sets no info on a tensorclass
        locked = data.is_locked
        if locked:
            data.unlock_()
        for key, value in info.items():
            value = _to_torch(value, data.device)
            data.set(key, expand_as_right(value, data) if value.ndim < data.ndim else value)
        if locked:
            data.lock_()
        return data

    def update_tensordict_priority(self, data: TensorDictBase) -> None:
        if isinstance(self._sampler, PrioritizedSampler) or not takes_priorities(self._sampler):
            return super().update_tensordict_priority(data)
        # TorchRL's own steps for a one-dimensional storage (ours refuse others)
        if data.ndim:
            priority = self._get_priority_vector(data)
        else:
            priority = torch.as_tensor(self._get_priority_item(data))
        index = data.get("index")
        while index.shape != priority.shape:
            index = index[..., 0]
        self.update_priority(index, priority)
