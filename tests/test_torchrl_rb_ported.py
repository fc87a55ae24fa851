"""pytorch/rl's test/rb scenarios (test_prioritized.py, test_samplers.py, test_her.py), run on
TorchRL's component and on ours side by side.

Each test is the scenario of one of TorchRL's tests, rewritten against public behaviour (what a
sample holds, how often an item is drawn) instead of TorchRL's private trees, so the same body
checks TorchRL's buffer (the reference: it must pass there too) and ours. Where ours differs on
purpose the test says so and checks what ours does instead, or skips naming the reason.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import (
    HERReplayBuffer,
    LazyTensorStorage,
    PrioritizedSampler,
    TensorDictReplayBuffer,
)

from chapter_trl.replay import make_replay_buffer
from chapter_trl.replay.samplers import (
    AnnealedPrioritizedSampler,
    BetaSchedule,
    CombinedSampler,
    RankPrioritizedSampler,
)
from tests.helpers.goal_data import UnitReachGoal, episodes

# --- prioritized (test_prioritized.py) ---------------------------------------------------------
# buffers a user builds: TorchRL's prioritized buffer (the reference) and ours, by strategy
PER_BUFFERS = ["torchrl", "p", "cp", "p-rank", "cp-rank"]


def per_buffer(name: str, capacity: int, batch: int, alpha: float = 0.7, beta: float = 0.9):
    if name == "torchrl":
        return TensorDictReplayBuffer(
            storage=LazyTensorStorage(capacity),
            sampler=PrioritizedSampler(capacity, alpha, beta),
            priority_key="td_error",
            batch_size=batch,
        )
    strategy, _, variant = name.partition("-")
    return make_replay_buffer(
        strategy,
        capacity,
        batch,
        alpha=alpha,
        beta=beta,
        prioritization="rank" if variant else "proportional",
    )


def settle(rb, name: str) -> None:
    """Rank PER re-sorts every ``sort_every`` priority updates (1,000 in the recipes), as the PER
    paper does; a test that reads the ranking right after an update sorts first."""
    if "rank" in name:
        (rb.sampler.base if name.startswith("c") else rb.sampler).sort()


def drawn(rb, name: str, batches: int = 1) -> torch.Tensor:
    """Indices the prioritized draw chose: CER's forced newest (the batch's last row) left out."""
    n_forced = 1 if name.startswith("c") else 0
    rows = [rb.sample() for _ in range(batches)]
    return torch.cat([r["index"][: r.numel() - n_forced] for r in rows])


def _seed(seed: int = 0) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)  # TorchRL's PrioritizedSampler draws from numpy's global RNG


def _items(n: int, start: int = 0) -> TensorDict:
    return TensorDict(
        {
            "a": torch.randn(n, 1),
            "td_error": torch.rand(n) / 10,
            "_idx": torch.arange(start, start + n),
        },
        [n],
    )


@pytest.mark.parametrize("name", PER_BUFFERS)
def test_samples_hold_what_was_written_then_what_replaced_it_then_the_strongly_updated(name):
    """TorchRL's test_prb / test_ptdrb: a batch holds the written items (priorities given in the
    data's ``td_error``), then those that replaced them at capacity; then one item given a huge
    priority fills the batch. Rank PER draws by rank, not magnitude: the item is then the most
    drawn, not the only one (rank 1 of 5 at alpha 0.7)."""
    _seed()
    rb = per_buffer(name, capacity=5, batch=5)
    first = _items(3)
    rb.extend(first)
    s = rb.sample()
    assert s.shape == (5,)
    torch.testing.assert_close(first[s["_idx"]]["a"], s["a"])

    second = _items(5, start=10)
    rb.extend(second)
    s = rb.sample()
    assert (s["_idx"] >= 10).all()  # the first items were all overwritten
    torch.testing.assert_close(second[s["_idx"] - 10]["a"], s["a"])

    strong = s["_idx"][0]
    s["td_error"] = torch.where(s["_idx"] == strong, 1e8, s["td_error"])
    rb.update_tensordict_priority(s)
    settle(rb, name)
    if "rank" in name:
        counts = torch.bincount(drawn(rb, name, batches=200), minlength=5)
        assert counts.argmax() == s["index"][s["_idx"] == strong][0]
    else:
        idx = drawn(rb, name)
        assert (rb.storage[idx]["_idx"] == strong).all()


@pytest.mark.parametrize("name", PER_BUFFERS)
def test_a_new_item_is_drawn_at_least_as_often_as_the_highest_priority_one(name):
    """TorchRL's test_prb_new_item_gets_max_priority: a new item (no priority given) enters at
    the largest priority seen, so PER samples new experience. Proportional: as often as the max
    item; rank PER ranks new items first, so at least as often."""
    _seed()
    rb = per_buffer(name, capacity=10, batch=8, alpha=1.0)
    rb.extend(TensorDict(a=torch.zeros(4), batch_size=[4]))
    rb.update_priority(torch.arange(4), torch.tensor([100.0, 1e-3, 1e-3, 1e-3]))
    settle(rb, name)
    rb.extend(TensorDict(a=torch.ones(1), batch_size=[1]))  # slot 4, at the default priority
    counts = torch.bincount(drawn(rb, name, batches=400), minlength=5).float()
    if name.startswith("c"):
        # CER forces slot 4 into every batch as well; the prioritized part still draws it
        assert counts[4] > 0.3 * counts.sum()
    elif "rank" in name:
        assert counts[4] >= counts[0] > counts[1]
    else:
        assert abs(counts[4] / counts[0] - 1) < 0.15 and counts[1:4].sum() < 0.01 * counts.sum()


@pytest.mark.parametrize("name", PER_BUFFERS)
def test_empty_forgets_the_priorities_it_held(name):
    """TorchRL's test_prioritized_sampler_lazy_empty_clears_pending: after ``empty()``, the
    slots written again start from the default priority, not from what they held."""
    _seed()
    rb = per_buffer(name, capacity=10, batch=8, alpha=1.0)
    rb.extend(TensorDict(a=torch.zeros(10), batch_size=[10]))
    rb.update_priority(torch.arange(10), torch.tensor([1e6] + [1e-3] * 9))
    rb.empty()
    with pytest.raises(RuntimeError, match="empty"):
        rb.sample()
    rb.extend(TensorDict(a=torch.ones(10), batch_size=[10]))
    counts = torch.bincount(drawn(rb, name, batches=200), minlength=10).float()
    assert counts[0] < 0.25 * counts.sum()  # 1/10 each, nothing left of slot 0's 1e6


@pytest.mark.parametrize("name", PER_BUFFERS)
@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_buffer_draws_as_the_original(name, how):
    """TorchRL's test_prioritized_sampler_lazy_copy_keeps_pending_priorities: a copy of a buffer
    whose writes are still pending draws exactly as the original (same RNG state)."""
    _seed()
    rb = per_buffer(name, capacity=16, batch=6)
    rb.extend(_items(12))
    rb.update_priority(torch.arange(6), torch.linspace(0.1, 3.0, 6))
    rb.extend(_items(3, start=12))  # pending: no sample since
    clone = copy.deepcopy(rb) if how == "deepcopy" else pickle.loads(pickle.dumps(rb))
    _seed(1)
    mine = [rb.sample() for _ in range(5)]
    _seed(1)
    theirs = [clone.sample() for _ in range(5)]
    for a, b in zip(mine, theirs):
        torch.testing.assert_close(a["index"], b["index"])
        torch.testing.assert_close(a["priority_weight"], b["priority_weight"])


def _sampler(name: str):
    return {
        "torchrl": lambda: PrioritizedSampler(20, 0.7, 0.5),
        "proportional": lambda: AnnealedPrioritizedSampler(20, 0.7, BetaSchedule(0.5)),
        "rank": lambda: RankPrioritizedSampler(20, 0.7, BetaSchedule(0.5), sort_every=1),
        "cer+rank": lambda: CombinedSampler(
            RankPrioritizedSampler(20, 0.7, BetaSchedule(0.5), sort_every=1)
        ),
    }[name]()


def _scramble(state, size: int = 20) -> None:
    """Overwrite every tensor, array and segment tree (TorchRL's sum/min trees) in a state dict
    in place."""
    for value in state.values() if isinstance(state, dict) else ():
        if type(value).__name__.endswith("SegmentTreeFp32"):
            value[torch.arange(size)] = torch.linspace(5.0, 1.0, size)
        elif isinstance(value, torch.Tensor):
            value.fill_(-1 if value.is_floating_point() else 0)
        elif isinstance(value, np.ndarray):
            value.fill(0)
        elif isinstance(value, dict):
            _scramble(value)


@pytest.mark.parametrize("name", ["torchrl", "proportional", "rank", "cer+rank"])
def test_a_loaded_state_does_not_share_memory_with_its_source(name):
    """TorchRL's test_prioritized_sampler_load_state_dict_decouples_from_source: a sampler
    loaded from a state dict draws the same after the source dict is overwritten (a checkpoint
    read with ``torch.load(mmap=True)`` is such a source)."""
    _seed()
    storage = LazyTensorStorage(20)
    rb = TensorDictReplayBuffer(storage=storage, sampler=_sampler(name), batch_size=8)
    rb.extend(TensorDict(a=torch.arange(20), batch_size=[20]))
    rb.update_priority(torch.arange(20), torch.linspace(0.1, 2.0, 20))
    state = rb.sampler.state_dict()
    loaded = _sampler(name)
    loaded.load_state_dict(state)
    _seed(1)
    before = loaded.sample(storage, 8)
    _scramble(state)
    _seed(1)
    after = loaded.sample(storage, 8)
    torch.testing.assert_close(before[0], after[0])
    torch.testing.assert_close(before[1]["priority_weight"], after[1]["priority_weight"])


def test_trajectories_in_a_two_dimensional_storage_are_refused_by_ours():
    """TorchRL's test_replay_buffer_trajectories samples [3, 4] trajectories with PER; ours rank
    and force single transitions and refuse such a storage at first use, naming it (tested in
    test_torchrl_contract.py); here TorchRL's behaviour is the reference that ours declines."""
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(100, ndim=2),
        sampler=CombinedSampler(AnnealedPrioritizedSampler(100, 0.7, BetaSchedule(0.9))),
        batch_size=3,
    )
    rb.extend(TensorDict(obs=torch.randn(3, 4, 5), batch_size=[3, 4]))
    with pytest.raises(ValueError, match="one-dimensional"):
        rb.sample()


# --- HER (test_her.py) ---------------------------------------------------------------------------
# TorchRL's HERReplayBuffer relabels a fraction her_ratio of each batch (its first rows); ours a
# fraction k/(k+1) (rows marked "her_relabelled"); ours in store mode writes k relabelled copies of
# each step when its episode ends (TorchRL has no such mode: its scenarios run on what is stored,
# the copies told by their goal, as no stored goal is the -5 of the originals). Same data, same
# checks, read from the sampled rows' own fields.
HER_BUFFERS = ["torchrl", "ours", "ours-store"]


def _reach_reward(td):
    return UnitReachGoal().compute_reward(td["achieved_goal"], td["desired_goal"], td)


def her_buffer(name: str, strategy: str, relabel: float, batch: int):
    """``relabel``: the fraction relabelled (TorchRL's her_ratio; ours k = f / (1 - f))."""
    if name == "torchrl":
        return HERReplayBuffer(
            reward_fn=_reach_reward,
            storage=LazyTensorStorage(200),
            batch_size=batch,
            her_ratio=relabel,
            strategy=strategy,
        )
    k = relabel / (1 - relabel)
    store = name == "ours-store"
    return make_replay_buffer(
        "h",
        200,
        batch,
        her_strategy=strategy,
        her_k=round(k) if store else k,
        her_mode="store" if store else "sample",
        goal_task=UnitReachGoal(),
    )


def relabelled(name: str, batch: TensorDict, relabel: float) -> torch.Tensor:
    if name == "torchrl":
        mask = torch.zeros(batch.numel(), dtype=torch.bool)
        mask[: int(batch.numel() * relabel)] = True
        return mask
    if name == "ours-store":
        return batch["desired_goal"][:, 0] != -5.0
    return batch["her_relabelled"].reshape(-1)


def _index(name, rb):
    batch, info = rb.sample(return_info=True)
    return batch, torch.as_tensor(info["index"]).reshape(-1)


@pytest.mark.parametrize("name", HER_BUFFERS)
def test_final_relabels_with_the_last_achieved_goal_of_the_episode(name):
    """TorchRL's test_final_strategy_uses_last_achieved and
    test_multi_episode_final_stays_within_episode."""
    torch.manual_seed(0)
    data = episodes([5, 8, 7], tag="step")
    rb = her_buffer(name, "final", relabel=0.8, batch=20)
    rb.extend(data)
    last = torch.tensor([4, 12, 19]).float()
    for _ in range(10):
        batch, index = _index(name, rb)
        m = relabelled(name, batch, 0.8)
        assert m.any()
        expected = last[batch["episode"][m]]
        torch.testing.assert_close(batch["desired_goal"][m][:, 0], expected)


@pytest.mark.parametrize("name", HER_BUFFERS)
def test_future_never_takes_a_goal_from_the_past(name):
    """TorchRL's test_future_goal_not_from_past, over several episodes: the goal's step is at
    or after the sampled step, within its episode."""
    torch.manual_seed(0)
    data = episodes([10, 12, 8], tag="step")
    rb = her_buffer(name, "future", relabel=0.8, batch=30)
    rb.extend(data)
    ends = torch.tensor([9, 21, 29])
    for _ in range(10):
        batch, index = _index(name, rb)
        m = relabelled(name, batch, 0.8)
        goal_step = batch["desired_goal"][m][:, 0].long()
        step = batch["achieved_goal"][m][:, 0].long()  # the step's own position (tag="step")
        assert m.any()
        assert (goal_step >= step).all()
        assert (goal_step <= ends[batch["episode"][m]]).all()


@pytest.mark.parametrize("name", HER_BUFFERS)
def test_episode_takes_a_goal_from_the_same_episode(name):
    """TorchRL's test_episode_strategy_stays_within_episode (there on one episode; here on three,
    so a goal from another episode would show)."""
    torch.manual_seed(0)
    data = episodes([6, 9, 5], tag="episode")
    rb = her_buffer(name, "episode", relabel=0.8, batch=20)
    rb.extend(data)
    for _ in range(10):
        batch, index = _index(name, rb)
        m = relabelled(name, batch, 0.8)
        assert m.any()
        torch.testing.assert_close(batch["desired_goal"][m][:, 0], batch["episode"][m].float())


@pytest.mark.parametrize("name", HER_BUFFERS)
def test_the_reward_is_recomputed_for_relabelled_rows_only(name):
    """TorchRL's test_reward_recomputed_for_her_transitions: stored rewards are a sentinel."""
    torch.manual_seed(0)
    rb = her_buffer(name, "future", relabel=0.8, batch=20)
    rb.extend(episodes([20], tag="step"))
    batch = rb.sample()
    m = relabelled(name, batch, 0.8)
    reward = batch["next", "reward"].reshape(-1)
    assert m.any() and (~m).any()
    assert (reward[m] != -99.0).all()
    assert (reward[~m] == -99.0).all()


@pytest.mark.parametrize("name", HER_BUFFERS)
def test_nothing_relabelled_leaves_the_stored_goals(name):
    """TorchRL's test_her_ratio_zero_unchanged (ours: her_k=0)."""
    torch.manual_seed(0)
    rb = her_buffer(name, "future", relabel=0.0, batch=20)
    data = episodes([20], tag="step")
    rb.extend(data)
    batch, index = _index(name, rb)
    torch.testing.assert_close(batch["desired_goal"], data["desired_goal"][index])


@pytest.mark.parametrize("name", HER_BUFFERS)
def test_goals_come_from_episodes_written_after_the_first_sample(name):
    """TorchRL's test_cache_rebuilds_after_extend / _after_add, by behaviour: once more episodes
    are written, relabelled goals come from them too."""
    torch.manual_seed(0)
    rb = her_buffer(name, "final", relabel=0.8, batch=40)
    rb.extend(episodes([10], tag="episode"))
    rb.sample()
    more = episodes([10, 10], tag="episode")
    more["achieved_goal"] += 1  # episodes 1 and 2 of the buffer
    more["next", "achieved_goal"] += 1
    rb.extend(more)
    goals = set()
    for _ in range(10):
        batch = rb.sample()
        goals |= set(batch["desired_goal"][relabelled(name, batch, 0.8)][:, 0].tolist())
    assert goals == {0.0, 1.0, 2.0}


@pytest.mark.parametrize("name", HER_BUFFERS)
def test_an_unknown_strategy_is_refused(name):
    """TorchRL's test_strategy_invalid."""
    with pytest.raises(ValueError):
        her_buffer(name, "bogus", relabel=0.8, batch=4)


def test_every_row_relabelled_has_no_equivalent_in_ours():
    """TorchRL's test_her_ratio_one_full_relabel: her_ratio=1 relabels the whole batch. Ours
    relabels k/(k+1) < 1 of it for every finite k (the HER paper's k; k=inf is refused), so the
    closest is a large k."""
    torch.manual_seed(0)
    rb = her_buffer("ours", "future", relabel=0.99, batch=200)
    rb.extend(episodes([25] * 8, tag="step"))
    with pytest.raises(ValueError, match="finite"):
        make_replay_buffer("h", 10, 2, her_k=float("inf"), goal_task=UnitReachGoal())
    share = torch.cat([rb.sample()["her_relabelled"] for _ in range(20)]).float().mean()
    assert 0.97 < share < 1.0
