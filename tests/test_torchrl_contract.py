"""Our samplers and buffers used as TorchRL's own replay-buffer tests use theirs (pytorch/rl's
test/rb: samplers, prioritized, composable buffers, HER), with TorchRL's components beside them
as the reference where one exists."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import (
    LazyTensorStorage,
    PrioritizedSampler,
    RandomSampler,
    SamplerWithoutReplacement,
    TensorDictReplayBuffer,
)

from chapter_trl.replay import make_replay_buffer
from chapter_trl.replay.samplers import (
    AnnealedPrioritizedSampler,
    BetaSchedule,
    CombinedSampler,
    RankPrioritizedSampler,
)
from tests.helpers.goal_data import SparseReachGoal, episode_stream


def _data(n, start=0):
    return TensorDict(x=torch.arange(start, start + n, dtype=torch.float32), batch_size=[n])


# the prioritized samplers a user can put in a TorchRL buffer: TorchRL's (the reference), ours
PRIORITIZED = {
    "torchrl": lambda: PrioritizedSampler(20, 1.0, 0.5),
    "proportional": lambda: AnnealedPrioritizedSampler(20, 1.0, BetaSchedule(0.5)),
    "rank": lambda: RankPrioritizedSampler(20, 1.0, BetaSchedule(0.5), sort_every=1),
    "cer+proportional": lambda: CombinedSampler(
        AnnealedPrioritizedSampler(20, 1.0, BetaSchedule(0.5))
    ),
    "cer+rank": lambda: CombinedSampler(
        RankPrioritizedSampler(20, 1.0, BetaSchedule(0.5), sort_every=1)
    ),
}


@pytest.mark.parametrize("strategy", ["p", "cp", "ph", "chp"])
@pytest.mark.parametrize("prioritization", ["proportional", "rank"])
def test_update_tensordict_priority_reaches_every_prioritized_sampler(strategy, prioritization):
    """TorchRL's losses and trainers update priorities with ``rb.update_tensordict_priority``;
    TorchRL's buffer only does it for a ``PrioritizedSampler``, so it silently skipped CER and
    rank PER. One transition given all the priority is then drawn nearly always."""
    torch.manual_seed(0)
    kw = {"goal_task": SparseReachGoal()} if "h" in strategy else {}
    rb = make_replay_buffer(strategy, 64, 16, alpha=1.0, prioritization=prioritization, **kw)
    data = episode_stream(1, [[32]]) if "h" in strategy else _data(32)
    rb.extend(data)
    batch = rb.sample()
    td = TensorDict(index=torch.arange(32), td_error=torch.full((32,), 1e-4), batch_size=[32])
    td["td_error"][5] = 100.0
    rb.update_tensordict_priority(td)
    if prioritization == "rank":
        (rb.sampler.base if hasattr(rb.sampler, "base") else rb.sampler).sort()
    drawn = torch.cat([rb.sample()["index"][: 16 - ("c" in strategy)] for _ in range(20)])
    assert batch.shape == (16,)
    assert (drawn == 5).float().mean() > 0.1  # rank 1 of 32 at alpha 1: P = 1 / H_32 = 0.25


@pytest.mark.parametrize("name", list(PRIORITIZED))
def test_a_second_buffer_on_a_shared_storage_samples_what_the_first_wrote(name):
    """TorchRL's writers mark written slots on every buffer attached to the storage."""
    torch.manual_seed(0)
    storage = LazyTensorStorage(20)
    first = TensorDictReplayBuffer(storage=storage, sampler=RandomSampler(), batch_size=4)
    second = TensorDictReplayBuffer(storage=storage, sampler=PRIORITIZED[name](), batch_size=4)
    first.extend(_data(10))
    drawn = torch.cat([second.sample()["index"] for _ in range(50)])
    assert set(drawn.tolist()) <= set(range(10)) and len(set(drawn.tolist())) > 5


@pytest.mark.parametrize("name", list(PRIORITIZED))
def test_a_sampler_built_on_a_filled_storage_samples_it(name):
    torch.manual_seed(0)
    storage = LazyTensorStorage(20)
    TensorDictReplayBuffer(storage=storage, batch_size=4).extend(_data(12))
    rb = TensorDictReplayBuffer(storage=storage, sampler=PRIORITIZED[name](), batch_size=4)
    drawn = torch.cat([rb.sample()["index"] for _ in range(50)])
    assert set(drawn.tolist()) <= set(range(12)) and len(set(drawn.tolist())) > 6


@pytest.mark.parametrize("name", list(PRIORITIZED))
def test_an_empty_buffer_refuses_to_sample_as_torchrl_does(name):
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(20), sampler=PRIORITIZED[name](), batch_size=4
    )
    with pytest.raises(RuntimeError, match="Cannot sample from an empty storage"):
        rb.sample()


@pytest.mark.parametrize("name", ["torchrl", "rank"])
def test_state_dict_restores_alpha_and_beta(name):
    """A sampler loaded from another's state draws as that one does (TorchRL's saves both)."""
    torch.manual_seed(0)
    np.random.seed(0)  # TorchRL's PrioritizedSampler draws from numpy's global RNG
    make = {
        "torchrl": lambda a: PrioritizedSampler(20, a, 0.3),
        "rank": lambda a: RankPrioritizedSampler(20, a, BetaSchedule(0.3), sort_every=1),
    }[name]
    storage = LazyTensorStorage(20)
    rb = TensorDictReplayBuffer(storage=storage, sampler=make(0.4), batch_size=8)
    rb.extend(_data(20))
    rb.update_priority(torch.arange(20), torch.linspace(0.1, 2.0, 20))
    other = make(0.9)
    other.load_state_dict(rb.sampler.state_dict())
    assert other._alpha == 0.4 and other._beta == rb.sampler._beta
    torch.manual_seed(1), np.random.seed(1)
    mine = rb.sampler.sample(storage, 8)
    torch.manual_seed(1), np.random.seed(1)
    theirs = other.sample(storage, 8)
    torch.testing.assert_close(mine[0], theirs[0])
    torch.testing.assert_close(mine[1]["priority_weight"], theirs[1]["priority_weight"])


def test_cer_over_a_without_replacement_sampler_ends_an_epoch_like_torchrl():
    """``for batch in rb`` ends when the sampler has run out, as with TorchRL's own buffer."""
    counts = {}
    for name, sampler in (
        ("torchrl", SamplerWithoutReplacement()),
        ("cer", CombinedSampler(SamplerWithoutReplacement(), 1)),
    ):
        rb = TensorDictReplayBuffer(storage=LazyTensorStorage(20), sampler=sampler, batch_size=5)
        rb.extend(_data(20))
        counts[name] = sum(1 for _, batch in zip(range(100), rb))
    assert counts["torchrl"] == 4
    assert counts["cer"] == 5  # 4 of 20 a batch, the newest forced beside them


def test_cer_with_as_many_forced_as_the_batch_does_not_ask_the_base_for_none():
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(20),
        sampler=CombinedSampler(SamplerWithoutReplacement(), 3),
        batch_size=3,
    )
    rb.extend(_data(20))
    assert rb.sample()["x"].tolist() == [17.0, 18.0, 19.0]


@pytest.mark.parametrize(
    "sampler",
    [
        lambda: CombinedSampler(RandomSampler(), 1),
        lambda: RankPrioritizedSampler(20, 0.6, BetaSchedule(0.4)),
    ],
    ids=["cer", "rank"],
)
def test_multidimensional_storages_are_refused_naming_what_is_supported(sampler):
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10, ndim=2), sampler=sampler())
    with pytest.raises(ValueError, match="one-dimensional storages only"):
        rb.extend(TensorDict(x=torch.zeros(5, 2), batch_size=[5, 2]))
        rb.sample(4)


@pytest.mark.parametrize("her_mode", ["sample", "store"])
def test_her_empty_forgets_the_episodes_it_held(her_mode):
    torch.manual_seed(0)
    rb = make_replay_buffer("h", 200, 32, goal_task=SparseReachGoal(), her_mode=her_mode, her_k=4)
    rb.extend(episode_stream(1, [[10, 10, 10]], seed=0))
    rb.empty()
    assert len(rb) == 0
    fresh = episode_stream(1, [[8, 8]], seed=1)
    fresh["observation"][:, 0] += 100  # episode ids 100, 101: goals must come from these
    fresh["achieved_goal"][:, 0] += 100
    fresh["next", "observation"][:, 0] += 100
    fresh["next", "achieved_goal"][:, 0] += 100
    rb.extend(fresh)
    batch = rb.sample()
    relabelled = batch["desired_goal"][batch["desired_goal"][:, 0] < 1000]
    assert len(relabelled) and (relabelled[:, 0] >= 100).all()


@pytest.mark.parametrize("her_k", [math.inf, float("nan"), -1])
def test_her_k_must_be_finite(her_k):
    with pytest.raises(ValueError, match="replay.her_k"):
        make_replay_buffer("h", 100, 10, goal_task=SparseReachGoal(), her_k=her_k)


@pytest.mark.parametrize("her_mode", ["sample", "store"])
def test_her_names_a_missing_goal_key(her_mode):
    rb = make_replay_buffer("h", 100, 10, goal_task=SparseReachGoal(), her_mode=her_mode)
    data = episode_stream(1, [[5]]).exclude("desired_goal")
    with pytest.raises(ValueError, match="HER needs the keys desired_goal in every"):
        rb.extend(data)
