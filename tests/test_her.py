"""HER relabelling checked against the episodes the transitions came from.

Synthetic episodes make every check exact: the achieved goal after step t of episode e is (e, t+1),
so a relabelled goal names the episode and the step it was taken from.
"""

import pytest
import torch

from chapter_trl.replay import make_replay_buffer
from tests.helpers.goal_data import SparseReachGoal, episode_stream, write


def relabelled_samples(rb, n_batches=200):
    batches = [rb.sample() for _ in range(n_batches)]
    return torch.cat(batches)


def check_relabelled(batch, strategy):
    m = batch["her_relabelled"]
    assert m.any()
    b = batch[m]
    ep, t = b["observation"][:, 0], b["observation"][:, 1]
    goal_ep, goal_after = b["desired_goal"][:, 0], b["desired_goal"][:, 1]
    length = b["length"].float()
    assert torch.equal(goal_ep, ep), "a goal came from another episode"
    assert torch.equal(b["next", "desired_goal"], b["desired_goal"])
    if strategy == "future":
        assert (goal_after >= t + 1).all() and (goal_after <= length).all()
    elif strategy == "final":
        assert torch.equal(goal_after, length)
    elif strategy == "episode":
        assert (goal_after >= 1).all() and (goal_after <= length).all()
    # reward and termination come from the goal functions
    reached = (b["next", "achieved_goal"] == b["desired_goal"]).all(-1, keepdim=True)
    assert torch.equal(b["next", "terminated"], reached)
    assert torch.equal(b["next", "reward"], reached.float() - 1)
    assert torch.equal(b["next", "done"], reached | b["next", "truncated"])
    # not-relabelled samples keep what was stored
    keep = batch[~m]
    assert (keep["desired_goal"] >= 1000).all() and (keep["next", "reward"] == -1).all()


@pytest.mark.parametrize("strategy", ["future", "final", "episode"])
@pytest.mark.parametrize("n_envs", [1, 4])
def test_goals_come_from_the_same_episode_after_wraparound(strategy, n_envs):
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(n_envs)
    lengths = [torch.randint(1, 30, (40,), generator=g).tolist() for _ in range(n_envs)]
    stream = episode_stream(n_envs, lengths)
    # capacity far below the stream: the buffer wraps several times, cutting episodes
    rb = make_replay_buffer(
        "h",
        97 * n_envs - n_envs * 0,
        64,
        her_strategy=strategy,
        goal_task=SparseReachGoal(),
        n_envs=n_envs,
    )
    write(rb, stream, chunk=4 * n_envs)
    check_relabelled(relabelled_samples(rb), strategy)


def test_relabelled_fraction_matches_k():
    torch.manual_seed(0)
    stream = episode_stream(1, [[10] * 100])  # every episode finished
    for k, frac in [(4, 0.8), (1, 0.5), (0, 0.0)]:
        rb = make_replay_buffer("h", 2000, 256, her_k=k, goal_task=SparseReachGoal())
        write(rb, stream, chunk=50)
        got = relabelled_samples(rb, 100)["her_relabelled"].float().mean().item()
        assert got == pytest.approx(frac, abs=0.01)


def test_running_episodes_are_not_relabelled():
    stream = episode_stream(1, [[50]])
    rb = make_replay_buffer("h", 100, 32, goal_task=SparseReachGoal())
    write(rb, stream[:49], chunk=7)  # the episode has not ended yet
    assert not relabelled_samples(rb, 20)["her_relabelled"].any()
    write(rb, stream[49:], chunk=1)
    check_relabelled(relabelled_samples(rb, 20), "future")


def test_goal_never_crosses_the_write_position():
    # one env, one long episode longer than the buffer: the oldest stored steps are overwritten
    stream = episode_stream(1, [[300]])
    rb = make_replay_buffer("h", 64, 64, her_strategy="episode", goal_task=SparseReachGoal())
    write(rb, stream, chunk=5)
    b = relabelled_samples(rb)
    b = b[b["her_relabelled"]]
    assert (b["desired_goal"][:, 1] >= 300 - 64 + 1).all()  # only steps still stored


@pytest.mark.parametrize("strategy", ["chp", "ph", "ch"])
def test_her_composes_with_cer_and_per(strategy):
    torch.manual_seed(0)
    stream = episode_stream(1, [[20] * 30])
    rb = make_replay_buffer(strategy, 400, 64, goal_task=SparseReachGoal())
    write(rb, stream, chunk=10)
    batch = relabelled_samples(rb, 50)
    check_relabelled(batch, "future")
    if "p" in strategy:
        rb.update_priority(batch["index"][:64], torch.rand(64))
        assert "priority_weight" in rb.sample().keys()


def test_store_mode_writes_k_relabelled_copies_per_transition():
    torch.manual_seed(0)
    stream = episode_stream(1, [[10] * 5])
    rb = make_replay_buffer("h", 1000, 32, her_mode="store", her_k=2, goal_task=SparseReachGoal())
    write(rb, stream, chunk=3)
    assert len(rb) == 50 * 3  # originals + 2 copies each
    stored = rb[:]
    copies = stored[stored["desired_goal"][:, 0] < 1000]
    assert copies.numel() == 100
    ep, t = copies["observation"][:, 0], copies["observation"][:, 1]
    assert torch.equal(copies["desired_goal"][:, 0], ep)
    assert (copies["desired_goal"][:, 1] >= t + 1).all()
    reached = (copies["next", "achieved_goal"] == copies["desired_goal"]).all(-1, keepdim=True)
    assert torch.equal(copies["next", "terminated"], reached)


@pytest.mark.parametrize(
    "kw,named",
    [
        ({"her_k": -1}, "replay.her_k=-1"),
        ({"her_strategy": "past"}, "replay.her_strategy='past'"),
        ({"her_mode": "both"}, "replay.her_mode='both'"),
        ({"goal_task": None}, "needs a goal task"),
    ],
)
def test_bad_her_values_are_named(kw, named):
    kw = {"goal_task": SparseReachGoal(), **kw}
    with pytest.raises(ValueError, match=named):
        make_replay_buffer("h", 100, 10, **kw)


def _cut_then_next_episode(n_envs):
    """Each env's episode 0 cut after 7 of its 20 steps (no done: a resume restarted it), then
    its whole episode 1 (10 steps)."""
    stream = episode_stream(n_envs, [[20, 10]] * n_envs)
    return stream[: 7 * n_envs], stream[20 * n_envs :]


@pytest.mark.parametrize("n_envs", [1, 3])
def test_an_episode_cut_on_resume_ends_where_it_was_cut(n_envs):
    torch.manual_seed(0)
    cut, following = _cut_then_next_episode(n_envs)
    rb = make_replay_buffer("h", 500, 64, goal_task=SparseReachGoal(), n_envs=n_envs)
    write(rb, cut, chunk=n_envs)
    rb.end_episodes(range(n_envs))
    write(rb, following, chunk=2 * n_envs)
    batch = relabelled_samples(rb)
    check_relabelled(batch, "future")  # goals from the transition's own episode only
    b = batch[batch["her_relabelled"]]
    from_cut = b["observation"][:, 0] % 2 == 0  # episode ids per env: 0, 1 / 2, 3 / ...
    assert from_cut.any(), "the cut episode counts as finished: its steps are relabelled"
    assert (b["desired_goal"][from_cut, 1] <= 7).all(), "a goal from past the cut"


def test_store_mode_relabels_an_episode_cut_on_resume_with_the_next_write():
    torch.manual_seed(0)
    cut, following = _cut_then_next_episode(1)
    rb = make_replay_buffer("h", 1000, 32, her_mode="store", her_k=2, goal_task=SparseReachGoal())
    write(rb, cut, chunk=1)
    rb.end_episodes([0])
    write(rb, following, chunk=5)
    assert len(rb) == (7 + 10) * 3  # originals + 2 copies each, the cut episode's included
    stored = rb[:]
    copies = stored[stored["desired_goal"][:, 0] < 1000]
    assert torch.equal(copies["desired_goal"][:, 0], copies["observation"][:, 0])
    from_cut = copies["observation"][:, 0] == 0
    assert from_cut.sum() == 14 and (copies["desired_goal"][from_cut, 1] <= 7).all()
    assert stored[-1]["desired_goal"][0] >= 1000  # the newest write is an original (CER)
