"""CER: the newest transition(s) are in every batch, over uniform and PER, across wrap-around."""

import pytest
import torch
from tensordict import TensorDict

from chapter_trl.replay import make_replay_buffer


def _td(start, n):
    return TensorDict(x=torch.arange(start, start + n, dtype=torch.float32), batch_size=[n])


@pytest.mark.parametrize("strategy", ["c", "cp"])
def test_newest_transition_in_every_batch_across_wraparound(strategy):
    torch.manual_seed(0)
    rb = make_replay_buffer(strategy, capacity=10, batch_size=8)
    for step in range(35):  # wraps the 10-slot buffer three times
        rb.extend(_td(step, 1))
        batch = rb.sample()
        assert batch.shape == (8,)
        assert batch["x"][-1].item() == step  # the newest, by content
        assert batch["index"][-1].item() == step % 10
        if strategy == "cp":  # no priority updates: every priority equal, every weight too
            assert batch["priority_weight"].tolist() == [1.0] * 8


def test_four_envs_force_the_newest_of_each():
    torch.manual_seed(0)
    rb = make_replay_buffer("cp", capacity=50, batch_size=16, n_latest=4)
    for t in range(30):  # time-major writes of 4 envs
        rb.extend(_td(4 * t, 4))
        batch = rb.sample()
        assert sorted(batch["x"][-4:].tolist()) == [4 * t, 4 * t + 1, 4 * t + 2, 4 * t + 3]


def test_forced_items_receive_priority_updates_and_base_draws_follow_per():
    torch.manual_seed(0)
    rb = make_replay_buffer("cp", capacity=20, batch_size=8, alpha=1.0)
    rb.extend(_td(0, 20))
    batch = rb.sample()
    forced = batch["index"][-1]
    assert forced.item() == 19
    rb.update_priority(batch["index"], torch.full((8,), 1e-3))
    tree = rb.sampler.base._sum_tree
    assert tree[19] == pytest.approx(1e-3 + 1e-6, rel=1e-4)
    # give item 3 almost all the mass: the 7 drawn indices are then nearly all 3
    rb.update_priority(torch.arange(20), torch.full((20,), 1e-4))
    rb.update_priority(torch.tensor([3]), torch.tensor([100.0]))
    drawn = torch.cat([rb.sample()["index"][:-1] for _ in range(50)])
    assert (drawn == 3).float().mean() > 0.95


def test_cer_weights_and_batch_shape_under_uniform():
    rb = make_replay_buffer("c", capacity=100, batch_size=32, n_latest=3)
    rb.extend(_td(0, 100))
    batch = rb.sample()
    assert batch.shape == (32,) and "priority_weight" not in batch.keys()
    assert batch["index"][-3:].tolist() == [97, 98, 99]


@pytest.mark.parametrize("n_latest", [0, 32, 40])
def test_n_latest_must_leave_room_in_the_batch(n_latest):
    with pytest.raises(ValueError, match=f"replay.n_latest={n_latest}"):
        make_replay_buffer("c", 100, 32, n_latest=n_latest)


def test_bad_strategy_word_lists_allowed():
    with pytest.raises(ValueError, match="replay.strategy='cxp'.*baseline, c, p, h"):
        make_replay_buffer("cxp", 100, 32)


@pytest.mark.parametrize(
    "word,letters", [("CPER", "cp"), ("chper", "chp"), ("PC", "cp"), ("baseline", ""), ("PER", "p")]
)
def test_seed_names_and_orders_are_accepted(word, letters):
    from chapter_trl.replay import parse_strategy

    assert parse_strategy(word) == frozenset(letters)
