"""Every strategy's buffer round-trips: after a reload the next samples equal the original's."""

import numpy as np
import pytest
import torch

from chapter_trl.replay import STRATEGIES, make_replay_buffer
from tests.test_her import ReachGoal, episode_stream, write


def _build(strategy, storage="tensor", **kw):
    return make_replay_buffer(
        strategy, 64, 16, goal_task=ReachGoal(), storage=storage, n_latest=2, beta_steps=50, **kw
    )


def _use(rb, rounds=5):
    for _ in range(rounds):
        batch = rb.sample()
        rb.update_priority(batch["index"], torch.rand(batch.numel()) + 0.01)


def _next_samples(rb, seed):
    torch.manual_seed(seed)
    np.random.seed(seed)  # PrioritizedSampler draws its mass from numpy's global RNG
    return [rb.sample() for _ in range(3)]


def _assert_same(a, b):
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x["index"], y["index"])
        for key in x.keys(True, True):
            assert torch.equal(x[key], y[key]), key


def _fill(rb):
    stream = episode_stream(1, [[7, 13, 9, 20, 11, 17, 5, 30, 12]])  # wraps the 64-slot buffer
    write(rb, stream[:100], chunk=6)


@pytest.mark.parametrize("her_mode", ["sample", "store"])
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_state_dict_round_trip(strategy, her_mode):
    if her_mode == "store" and "h" not in strategy:
        pytest.skip("her_mode only applies to H strategies")
    torch.manual_seed(0)
    rb = _build(strategy, her_mode=her_mode)
    _fill(rb)
    _use(rb)
    state = rb.state_dict()
    copy = _build(strategy, her_mode=her_mode)
    copy.load_state_dict(state)
    _assert_same(_next_samples(rb, 7), _next_samples(copy, 7))
    # and the reload keeps working on new writes (HER bookkeeping, CER's newest items)
    tail = episode_stream(1, [[7, 13, 9, 20, 11, 17, 5, 30, 12]])[100:]
    for buffer in (rb, copy):  # store mode draws goals as it writes: same RNG state for both
        torch.manual_seed(1)
        write(buffer, tail, chunk=6)
    _assert_same(_next_samples(rb, 8), _next_samples(copy, 8))


@pytest.mark.parametrize("strategy", ["baseline", "cp", "chp"])
def test_memmap_dumps_and_loads(strategy, tmp_path):
    torch.manual_seed(0)
    rb = _build(strategy, storage="memmap")
    _fill(rb)
    _use(rb)
    rb.dumps(tmp_path / "rb")
    copy = _build(strategy, storage="memmap")
    copy.loads(tmp_path / "rb")
    _assert_same(_next_samples(rb, 3), _next_samples(copy, 3))


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_checkpoint_state_holds_only_the_filled_rows(strategy):
    """A part-filled buffer saves its filled rows (not the preallocated capacity), reloads into a
    fresh buffer to the same next samples, and keeps taking writes up to its capacity."""
    from chapter_trl.replay import buffer_state_dict, load_buffer_state_dict

    torch.manual_seed(0)
    rb = _build(strategy)
    stream = episode_stream(1, [[7, 13, 9, 20, 11, 17, 5, 30, 12]])
    write(rb, stream[:30], chunk=6)
    _use(rb)
    state = buffer_state_dict(rb)
    rows = state["_storage"]["_storage"]
    assert len(rb) < 64
    assert {v.shape[0] for v in rows.values()} == {len(rb)}
    copy = _build(strategy)
    load_buffer_state_dict(copy, state)
    assert len(copy) == len(rb)
    _assert_same(_next_samples(rb, 7), _next_samples(copy, 7))
    for buffer in (rb, copy):  # past the saved rows and round the 64-slot ring
        torch.manual_seed(1)
        write(buffer, stream[30:100], chunk=6)
    assert len(copy) == 64
    _assert_same(_next_samples(rb, 8), _next_samples(copy, 8))
    # a full buffer is saved whole, and reloads the same
    full = buffer_state_dict(rb)
    assert "_capacity" not in full["_storage"]
    again = _build(strategy)
    load_buffer_state_dict(again, full)
    _assert_same(_next_samples(rb, 9), _next_samples(again, 9))
