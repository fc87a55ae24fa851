"""The buffer every strategy returns: TorchRL's ``TensorDictReplayBuffer``, with its priority
update from a TensorDict reaching our PER samplers too."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import PrioritizedSampler, TensorDictReplayBuffer

from chapter_trl.replay.samplers import CombinedSampler, RankPrioritizedSampler


def takes_priorities(sampler) -> bool:
    """Whether ``sampler`` samples by priority: TorchRL's ``PrioritizedSampler``, rank PER, or
    CER around either."""
    if isinstance(sampler, CombinedSampler):
        return takes_priorities(sampler.base)
    return isinstance(sampler, PrioritizedSampler | RankPrioritizedSampler)


class ReplayBuffer(TensorDictReplayBuffer):
    """``TensorDictReplayBuffer`` whose ``update_tensordict_priority`` (what TorchRL's trainers
    and losses call) also updates ``RankPrioritizedSampler`` and ``CombinedSampler``: TorchRL's
    checks ``isinstance(sampler, PrioritizedSampler)`` and silently does nothing for them."""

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
