"""Shared pieces of the replay tests: buffers built, used, filled and compared."""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDict

from chapter_trl.replay import make_replay_buffer
from tests.helpers.goal_data import SparseReachGoal, episode_stream, write


def tensor_data(n: int) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            "observation": torch.randn(n, 4, generator=g),
            "action": torch.randint(2, (n,), generator=g),
            "pixels": torch.randint(0, 255, (n, 2, 3), dtype=torch.uint8, generator=g),
            "next": {"reward": torch.randn(n, 1, generator=g), "done": torch.zeros(n, 1).bool()},
        },
        [n],
    )


def assert_equal_tds(a, b) -> None:
    assert type(a) is type(b) and a.batch_size == b.batch_size
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert a[key].dtype == b[key].dtype and torch.equal(a[key], b[key]), key
    assert a["next"].batch_size == b["next"].batch_size


def chi2_critical(df, z=3.09):  # upper 0.1% point, Wilson-Hilferty approximation
    return df * (1 - 2 / (9 * df) + z * math.sqrt(2 / (9 * df))) ** 3


def build_buffer(strategy, storage="tensor", **kw):
    return make_replay_buffer(
        strategy,
        64,
        16,
        goal_task=SparseReachGoal(),
        storage=storage,
        n_latest=2,
        beta_steps=50,
        **kw,
    )


def use_buffer(rb, rounds=5):
    for _ in range(rounds):
        batch = rb.sample()
        rb.update_priority(batch["index"], torch.rand(batch.numel()) + 0.01)


def next_samples(rb, seed):
    torch.manual_seed(seed)
    np.random.seed(seed)  # PrioritizedSampler draws its mass from numpy's global RNG
    return [rb.sample() for _ in range(3)]


def assert_same_samples(a, b):
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x["index"], y["index"])
        for key in x.keys(True, True):
            assert torch.equal(x[key], y[key]), key


def fill_buffer(rb):
    stream = episode_stream(1, [[7, 13, 9, 20, 11, 17, 5, 30, 12]])  # wraps the 64-slot buffer
    write(rb, stream[:100], chunk=6)
