"""pytorch/rl's test/rb/test_composable.py grid and test_rb_core.py scenarios, with our samplers
and buffer in them.

TorchRL's composable test builds every (buffer class, storage, writer, sampler, data type, size)
and checks that ``repr``, ``add``, ``extend``, ``sample``, indexing and pickling hold. Users drop
our samplers into their own TorchRL buffers the same way, so the same grid runs here with ours in
the sampler slot (uniform, both PERs, CER around each, CER around a without-replacement base) and
our ``ReplayBuffer`` in the buffer slot, TorchRL's own ``RandomSampler`` and ``PrioritizedSampler``
beside them as the reference. The bodies follow TorchRL's, trimmed of its compile and Windows
branches; the grid is smaller (two sizes, no RNG-subclass buffers, which change no sampler code).

The core scenarios (a buffer's own generator, cursor, add/empty/extend/sample/index, in-place
writes, epochs without replacement, batch-size errors, trajectories under PER) follow below on
ours, TorchRL's buffers as the reference where they share the scenario, and test_rb_transforms.py's
TestTransforms on our buffers for every strategy kind (HER in both modes). Not ported, as we ship
nothing they test: consumption (``consume``), prefetch, sample units, sequence samplers,
``update_if_present``, distributed/remote buffers, stats, TorchRL's own transforms' behaviour.
"""

from __future__ import annotations

import pickle

import pytest
import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from torch.utils._pytree import tree_flatten, tree_map
from torchrl.data import ReplayBuffer as TorchRLReplayBuffer
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers import samplers, writers
from torchrl.data.replay_buffers.storages import LazyMemmapStorage, LazyTensorStorage, ListStorage

from chapter_trl.replay import make_replay_buffer
from chapter_trl.replay.buffer import ReplayBuffer
from chapter_trl.replay.samplers import (
    AnnealedPrioritizedSampler,
    BetaSchedule,
    CombinedSampler,
    RankPrioritizedSampler,
    UniformSampler,
)
from tests.helpers.goal_data import UnitReachGoal, episodes

BATCH = 3


def _annealed(size):
    return AnnealedPrioritizedSampler(size, 0.8, BetaSchedule(0.9, steps=10))


def _rank(size):
    return RankPrioritizedSampler(size, 0.8, BetaSchedule(0.9, steps=10))


SAMPLERS = {  # name -> sampler for a storage of `size`
    "torchrl-random": lambda size: samplers.RandomSampler(),
    "torchrl-prioritized": lambda size: samplers.PrioritizedSampler(size, 0.8, 0.9),
    "uniform": lambda size: UniformSampler(),
    "annealed": _annealed,
    "rank": _rank,
    "cer-random": lambda size: CombinedSampler(samplers.RandomSampler()),
    "cer-without-replacement": lambda size: CombinedSampler(samplers.SamplerWithoutReplacement()),
    "cer-annealed": lambda size: CombinedSampler(_annealed(size)),
    "cer-rank": lambda size: CombinedSampler(_rank(size)),
}
WRITERS = {"round-robin": writers.RoundRobinWriter, "max-value": writers.TensorDictMaxValueWriter}
BUFFERS = [  # (buffer class, storage class, data type), TorchRL's grid with ours added
    (TorchRLReplayBuffer, ListStorage, "tensor"),
    (TorchRLReplayBuffer, LazyTensorStorage, "tensor"),
    (TorchRLReplayBuffer, LazyTensorStorage, "tensordict"),
    (TorchRLReplayBuffer, LazyTensorStorage, "pytree"),
    (TorchRLReplayBuffer, LazyMemmapStorage, "tensordict"),
    (TensorDictReplayBuffer, ListStorage, "tensordict"),
    (TensorDictReplayBuffer, LazyTensorStorage, "tensordict"),
    (ReplayBuffer, ListStorage, "tensordict"),
    (ReplayBuffer, LazyTensorStorage, "tensordict"),
    (ReplayBuffer, LazyMemmapStorage, "tensordict"),
]


def _id(value) -> str:
    return value.__name__ if isinstance(value, type) else str(value)


grid = pytest.mark.parametrize(
    "rb_type,storage,datatype",
    BUFFERS,
    ids=[f"{b.__module__.split('.')[0]}.{b.__name__}-{s.__name__}-{d}" for b, s, d in BUFFERS],
)
by_sampler = pytest.mark.parametrize("sampler", list(SAMPLERS))
by_writer = pytest.mark.parametrize("writer", list(WRITERS))
by_size = pytest.mark.parametrize("size", [3, 100])


def make_rb(rb_type, size, sampler, writer, storage, **kwargs):
    return rb_type(
        storage=storage(size),
        sampler=SAMPLERS[sampler](size),
        writer=WRITERS[writer](),
        batch_size=BATCH,
        **kwargs,
    )


def datum(datatype):
    if datatype == "tensor":
        return torch.randint(100, (1,))
    if datatype == "tensordict":
        return TensorDict({"a": torch.randint(100, (1,)), "next": {"reward": torch.randn(1)}}, [])
    return {"a": torch.randint(100, (1,)), "b": {"c": [torch.zeros(3), (torch.ones(2),)]}}


def data(datatype, size):
    if datatype == "tensor":
        return torch.randint(100, (size, 1))
    if datatype == "tensordict":
        return TensorDict(
            {"a": torch.randint(100, (size, 1)), "next": {"reward": torch.randn(size, 1)}},
            [size],
        )
    return {
        "a": torch.randint(100, (size, 1)),
        "b": {"c": [torch.zeros(size, 3), (torch.ones(size, 2),)]},
    }


def refused_by_writer(writer, value) -> bool:
    """TorchRL's max-value writer takes tensor collections only (its own test checks the error)."""
    return writer == "max-value" and not is_tensor_collection(value)


def same(a, b) -> bool:
    if isinstance(a, TensorDictBase):
        keys = set(a.keys()) & set(b.keys())
        a = a.exclude("index").select(*keys, strict=False)
        b = b.select(*a.keys(), strict=False)
    if isinstance(a, torch.Tensor | TensorDictBase):
        return bool((a == b).all())
    return all((x == y).all() for x, y in zip(tree_flatten(a)[0], tree_flatten(b)[0]))


def rows(value, n):
    if isinstance(value, torch.Tensor | TensorDictBase):
        return list(value)
    return [tree_map(lambda x, t=t: x[t], value) for t in range(n)]


def written(rb_type, sampler, writer, storage, size, value, method="extend"):
    """A buffer of the grid with ``value`` written by ``method``; None where TorchRL's max-value
    writer refuses the value (checking its error, as TorchRL's test does)."""
    torch.manual_seed(0)
    rb = make_rb(rb_type, size, sampler, writer, storage)
    if refused_by_writer(writer, value):
        with pytest.raises(RuntimeError, match="expects data to be a tensor collection"):
            getattr(rb, method)(value)
        return None
    getattr(rb, method)(value)
    return rb


def composable(test):
    return grid(by_sampler(by_writer(by_size(test))))


@composable
def test_rb_repr(rb_type, sampler, writer, storage, size, datatype):
    rb = written(rb_type, sampler, writer, storage, size, datum(datatype), "add")
    if rb is not None:
        assert str(rb)
        rb.sample()
        assert str(rb)


@composable
def test_add(rb_type, sampler, writer, storage, size, datatype):
    value = datum(datatype)
    rb = written(rb_type, sampler, writer, storage, size, value, "add")
    if rb is not None:
        assert len(rb) == 1
        assert same(rows(rb.sample(1), 1)[0], value)


@composable
def test_extend(rb_type, sampler, writer, storage, size, datatype):
    batch = data(datatype, 5)
    if writer == "max-value" and is_tensor_collection(batch):  # the kept rows win its contest
        batch["next", "reward"][-min(size, 5) :] = 1_000_000
    rb = written(rb_type, sampler, writer, storage, size, batch)
    if rb is None:
        return
    assert len(rb) == min(size, 5)
    stored = list(rb.storage)
    for row in rows(batch, 5)[-len(rb) :]:  # every row the buffer should keep is in its storage
        assert any(same(row, b) for b in stored)
    rb.extend(data(datatype, 2 * size + 2))  # wrapping around the storage more than once
    assert len(rb) == size
    rb.sample()


@composable
def test_sample(rb_type, sampler, writer, storage, size, datatype):
    batch = data(datatype, 5)
    rb = written(rb_type, sampler, writer, storage, size, batch)
    if rb is not None:
        for row in rows(rb.sample(), BATCH):  # every sampled row is one that was written
            assert any(same(d, row) for d in rows(batch, 5))


@composable
def test_index(rb_type, sampler, writer, storage, size, datatype):
    rb = written(rb_type, sampler, writer, storage, size, data(datatype, 5))
    if rb is not None:
        d1, d2 = rb[2], rb.storage[2]
        if type(d1) is not type(d2):
            d1 = d1[0]
        assert same(d1, d2)


@composable
def test_pickable(rb_type, sampler, writer, storage, size, datatype):
    rb = make_rb(rb_type, size, sampler, writer, storage, delayed_init=False)
    rb2 = pickle.loads(pickle.dumps(rb))
    assert rb.__dict__.keys() == rb2.__dict__.keys()
    for key in sorted(rb.__dict__):
        assert isinstance(rb.__dict__[key], type(rb2.__dict__[key]))


# --- test_rb_core.py -----------------------------------------------------------------------------
OURS = [name for name in SAMPLERS if not name.startswith("torchrl")]
PRIORITIZED = ["torchrl-prioritized", "annealed", "rank", "cer-annealed", "cer-rank"]


def td_rb(sampler: str, size: int, storage=LazyTensorStorage, **kwargs):
    """Our buffer around ``sampler``; TorchRL's ``TensorDictReplayBuffer`` for TorchRL's own."""
    cls = TensorDictReplayBuffer if sampler.startswith("torchrl") else ReplayBuffer
    return cls(
        storage=storage(size) if storage else None,
        sampler=SAMPLERS[sampler](size),
        priority_key="td_error",
        batch_size=BATCH,
        **kwargs,
    )


def numbered(n: int) -> TensorDict:
    return TensorDict({"a": torch.arange(n), "b": {"c": torch.arange(n) * 10}}, [n])


# TestRNG: a buffer's own generator makes its draws repeat, whatever the global RNG does
def _seeded(sampler: str) -> ReplayBuffer:
    rb = td_rb(sampler, 100, generator=torch.Generator().manual_seed(1))
    rb.extend(numbered(100))
    rb.update_priority(torch.arange(100), torch.arange(1, 101).float())
    return rb


# a without-replacement sampler's draws also depend on the epoch it is in, not only the generator
WITH_REPLACEMENT = [name for name in SAMPLERS if name != "cer-without-replacement"]


@pytest.mark.parametrize("sampler", WITH_REPLACEMENT)
def test_a_buffers_generator_makes_its_draws_repeat(sampler):
    rb = _seeded(sampler)
    state = rb._rng.get_state()
    a = rb.sample(32)["a"]
    torch.manual_seed(123)  # the global RNG moves: it must not matter
    rb._rng.set_state(state)
    b = rb.sample(32)["a"]
    assert (a == b).all()
    assert (a != rb.sample(32)["a"]).any()


@pytest.mark.parametrize("sampler", WITH_REPLACEMENT)
@pytest.mark.parametrize("how", ["state_dict", "dumps"])
def test_a_restored_generator_draws_again_what_it_drew(sampler, how, tmp_path):
    rb = _seeded(sampler)
    saved = rb.state_dict() if how == "state_dict" else rb.dumps(tmp_path)
    if how == "state_dict":
        assert saved.get("_rng") is not None
    a = rb.sample(32)
    rb.load_state_dict(saved) if how == "state_dict" else rb.loads(tmp_path)
    b = rb.sample(32)
    assert (a["a"] == b["a"]).all()
    if "priority_weight" in a.keys():
        assert torch.equal(a["priority_weight"], b["priority_weight"])
    assert (a["a"] != rb.sample(32)["a"]).any()


# TestBuffers: one-dimensional storages of several kinds and sizes (None: TorchRL's default)
STORAGES = [None, ListStorage, LazyTensorStorage, LazyMemmapStorage]
by_storage = pytest.mark.parametrize(
    "storage", STORAGES, ids=[s.__name__ if s else "default" for s in STORAGES]
)
by_our_sampler = pytest.mark.parametrize("sampler", OURS)
by_size3 = pytest.mark.parametrize("size", [3, 5, 100])


def _default_storage(sampler, size, storage):
    # TorchRL's default storage holds 1,000 items; a prioritized sampler is made for `size`
    return (
        None
        if storage is None and sampler in ("uniform", "cer-random")
        else (storage or ListStorage)
    )


def core(test):
    return by_our_sampler(by_storage(by_size3(test)))


def core_rb(sampler, storage, size):
    torch.manual_seed(0)
    return td_rb(sampler, size, _default_storage(sampler, size, storage))


@core
def test_cursor_position(sampler, storage, size):
    rb = core_rb(sampler, storage, size)
    rb.extend(numbered(5))
    if size > 5 or _default_storage(sampler, size, storage) is None:
        assert rb.writer._cursor == 5
    elif size < 5:
        assert rb.writer._cursor == 5 - size
    else:
        assert rb.writer._cursor == 0
        rb.extend(numbered(size - 1))
        assert rb.writer._cursor == size - 1


@core
def test_add_then_empty_then_add(sampler, storage, size):
    rb = core_rb(sampler, storage, size)
    datum = TensorDict({"a": torch.randint(100, (1,))}, [])
    for _ in range(2):
        rb.add(datum)
        assert (rb.sample(1)[0]["a"] == datum["a"]).all()
        rb.empty()
        with pytest.raises(RuntimeError, match="Cannot sample from an empty storage"):
            rb.sample()


@core
def test_extend_keeps_the_newest_and_samples_only_what_was_written(sampler, storage, size):
    rb = core_rb(sampler, storage, size)
    rb.extend(numbered(5))
    kept = set(range(5)[-len(rb) :])
    assert {int(row["a"]) for row in rb.storage} == kept
    drawn = rb.sample()
    assert set(drawn["a"].tolist()) <= kept
    assert (drawn["b", "c"] == drawn["a"] * 10).all()  # rows stay whole
    assert (rb[2]["a"] == rb.storage[2]["a"]).all()


@core
def test_indexing_a_buffer_that_is_not_full(sampler, storage, size):
    rb = core_rb(sampler, storage, size)
    rb.extend(numbered(size - 1))
    assert len(rb[: size - 1]) == size - 1
    assert len(rb[size - 2 :]) == 1


@pytest.mark.parametrize("sampler", OURS)
def test_in_place_writes_reach_the_storage(sampler):
    rb = td_rb(sampler, 10)
    rb.extend(TensorDict({"a": torch.zeros(10), "b": torch.ones(10)}, [10]))
    rb.set_at_("a", torch.tensor([99.0, 99.0]), torch.tensor([2, 5]))
    assert rb["a"][2] == rb["a"][5] == 99.0 and rb["a"][0] == 0.0 and rb["b"][2] == 1.0
    rb.set_("a", torch.full((10,), 42.0))
    assert (rb["a"] == 42.0).all() and (rb["b"] == 1.0).all()
    rb.update_(TensorDict({"a": torch.full((10,), 7.0), "b": torch.full((10,), 8.0)}, [10]))
    assert (rb["a"] == 7.0).all() and (rb["b"] == 8.0).all()
    rb.sample()


@pytest.mark.parametrize("drop_last", [False, True])
def test_epochs_without_replacement_repeat_under_cer(drop_last):
    """TorchRL's multi-loop test: every pass over the buffer ends, and the next pass is whole.
    Under CER each batch is 4 drawn + the newest, so a pass over 10 items is 3 batches (2 when the
    short last one is dropped), each holding item 9."""
    rb = TorchRLReplayBuffer(
        batch_size=5,
        storage=ListStorage(10),
        sampler=CombinedSampler(samplers.SamplerWithoutReplacement(drop_last=drop_last)),
    )
    rb.extend(torch.arange(10))
    for _ in range(2):
        batches = list(rb)
        assert len(batches) == (2 if drop_last else 3)
        assert all(int(b[-1]) == 9 for b in batches)
        drawn = torch.cat([b[:-1] for b in batches]).tolist()
        assert len(drawn) == len(set(drawn))  # without replacement within a pass


def test_batch_size_errors_are_torchrls_under_cer():
    rb = TorchRLReplayBuffer(
        storage=ListStorage(10),
        sampler=CombinedSampler(samplers.SamplerWithoutReplacement(drop_last=False)),
    )
    rb.extend(torch.zeros(10))
    assert len(rb.sample(3)) == 3
    with pytest.raises(RuntimeError, match="Batch_size was not specified"):
        list(rb)
    with pytest.raises(RuntimeError, match="batch_size not specified"):
        rb.sample()
    with pytest.raises(ValueError, match="Samplers with drop_last=True"):
        TorchRLReplayBuffer(
            storage=ListStorage(10),
            sampler=CombinedSampler(samplers.SamplerWithoutReplacement(drop_last=True)),
        )


@pytest.mark.parametrize("sampler", PRIORITIZED)
@pytest.mark.parametrize("stack", [False, True])
def test_trajectories_in_a_list_storage_under_per(sampler, stack):
    """TorchRL's trajectory test: [3, 4] trajectories, one per list slot, prioritized by their
    steps' TD errors reduced to one priority a slot; weights positive, shape kept."""
    traj = TensorDict({"obs": torch.randn(3, 4, 5), "actions": torch.randn(3, 4, 2)}, [3, 4])
    if stack:
        traj = torch.stack([td.to_tensordict() for td in traj], 0)
    rb = td_rb(sampler, 5, ListStorage)
    rb.extend(traj)
    batch = rb.sample()
    batch.set("td_error", torch.rand(3, 4))
    rb.update_tensordict_priority(batch)
    batch = rb.sample(include_info=True)
    assert (batch.get("priority_weight") > 0).all()
    assert batch.batch_size == torch.Size([3, 4])


@pytest.mark.parametrize("her_mode", ["sample", "store"])
@pytest.mark.parametrize("strategy", ["h", "ch", "hp", "chp"])
def test_a_her_buffers_generator_makes_its_goals_repeat(her_mode, strategy):
    """HER draws which rows to relabel and their goals; with the buffer's generator those repeat
    as TorchRL's index draws do, whatever the global RNG does."""

    def draw(global_seed):
        rb = make_replay_buffer(
            strategy,
            200,
            16,
            her_mode=her_mode,
            her_strategy="future",
            goal_task=UnitReachGoal(),
            generator=torch.Generator().manual_seed(7),
        )
        torch.manual_seed(global_seed)
        rb.extend(episodes([5, 9, 6, 12], tag="step"))
        batch = rb.sample()
        return batch["index"], batch["desired_goal"], batch["next", "reward"]

    first, second = draw(0), draw(1)
    for a, b in zip(first, second):
        assert torch.equal(a, b)
    assert (first[1] != -5.0).any()  # some goals were relabelled


# --- test_rb_transforms.py (TestTransforms) ------------------------------------------------------
# ours by strategy, HER in both modes: sample-time transforms see the batch the loss sees (after
# HER's relabelling), write-time ones (invert=True) what is stored
TRANSFORM_BUFFERS = ["baseline", "c", "p", "h", "chp", "h-store"]


def goal_rb(name: str, **kwargs):

    strategy, _, mode = name.partition("-")
    return make_replay_buffer(
        strategy, 200, 16, her_mode=mode or "sample", goal_task=UnitReachGoal(), **kwargs
    )


def goal_data():

    data = episodes([6, 9, 5], tag="step")
    data["pixels"] = torch.randn(20, 2, 3, 1)  # an image-like key for shape transforms
    return data


@pytest.mark.parametrize("name", TRANSFORM_BUFFERS)
@pytest.mark.parametrize("how", ["append", "insert"])
def test_an_added_transform_sees_the_sampled_batch(name, how):
    from torchrl.envs.transforms import CatTensors

    rb = goal_rb(name)
    rb.extend(goal_data())
    keys = ["observation", "desired_goal"]
    cat = CatTensors(in_keys=keys, out_key="obs_goal", del_keys=False, sort=False)
    rb.append_transform(cat) if how == "append" else rb.insert_transform(0, cat)
    batch = rb.sample()
    assert batch["obs_goal"].shape == (16, 7)
    torch.testing.assert_close(batch["obs_goal"][:, 4:], batch["desired_goal"])  # relabelled


@pytest.mark.parametrize("name", TRANSFORM_BUFFERS)
def test_transforms_given_at_init_and_inserted_run_in_order(name):
    from torchrl.envs.transforms import FlattenObservation, SqueezeTransform

    flatten = FlattenObservation(-2, -1, in_keys=["pixels"], out_keys=["flat"])
    rb = goal_rb(name, transforms=[flatten])
    rb.extend(goal_data())
    assert rb.sample()["flat"].shape == (16, 2, 3, 1)[:1] + (2, 3)  # [16, 2, 3 * 1]
    rb.insert_transform(0, SqueezeTransform(-1, in_keys=["pixels"]))  # before the flatten
    assert rb.sample()["flat"].shape == (16, 6)
    with pytest.raises(ValueError):
        rb.insert_transform(10, SqueezeTransform(-1, in_keys=["pixels"]))


@pytest.mark.parametrize("name", TRANSFORM_BUFFERS)
def test_a_callable_transform_and_an_inverted_one(name):
    rb = goal_rb(name)
    data = goal_data()
    data["pixels"] = torch.zeros_like(data["pixels"])

    def add_one(td):
        td["pixels"] += 1
        return td

    rb.append_transform(add_one, invert=True)  # at write time, on what is stored
    rb.extend(data)
    assert (rb.storage[: len(rb)]["pixels"] == 1).all()
    rb.append_transform(lambda td: td.set("marked", torch.ones(td.shape)))  # a plain callable
    assert (rb.sample()["marked"] == 1).all()
