"""Our storages' faster gather gives what TorchRL's own ``get`` gives, for every index."""

import pytest
import torch
from torchrl.data import LazyMemmapStorage, LazyTensorStorage

from chapter_trl.replay.storage import GatherMemmapStorage, GatherTensorStorage
from tests.helpers.replay_data import assert_equal_tds, tensor_data

PAIRS = [(LazyTensorStorage, GatherTensorStorage), (LazyMemmapStorage, GatherMemmapStorage)]


@pytest.mark.parametrize("theirs,ours", PAIRS, ids=["tensor", "memmap"])
@pytest.mark.parametrize("full", [False, True])
def test_every_index_gets_what_torchrls_storage_gets(theirs, ours, full):
    capacity, n = 40, 40 if full else 25  # a storage filled in part, then wholly
    a, b = theirs(capacity), ours(capacity)
    for s in (a, b):
        s.set(torch.arange(n), tensor_data(n))
    g = torch.Generator().manual_seed(1)
    indices = [
        torch.randint(n, (64,), generator=g),  # a sampled batch: the fast gather
        torch.tensor([0, n - 1, 3, 3]),
        torch.tensor([-1, 2]),  # negative: TorchRL's meaning (from the filled end)
        torch.randint(n, (5,), generator=g).int(),  # int32
        3,
        slice(2, 9),
    ]
    for index in indices:
        assert_equal_tds(a.get(index), b.get(index))
    with pytest.raises(IndexError):
        a.get(torch.tensor([n]) if not full else torch.tensor([capacity]))
    with pytest.raises(IndexError):
        b.get(torch.tensor([n]) if not full else torch.tensor([capacity]))


def test_a_non_tensor_leaf_goes_to_torchrls_get():
    a, b = LazyTensorStorage(10), GatherTensorStorage(10)
    data = tensor_data(6)
    data["name"] = ["step"] * 6  # non-tensor data
    for s in (a, b):
        s.set(torch.arange(6), data)
    index = torch.tensor([1, 4])
    assert b.get(index)["name"] == a.get(index)["name"]
    assert_equal_tds(a.get(index).exclude("name"), b.get(index).exclude("name"))
