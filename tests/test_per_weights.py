"""PER's importance weights: both normalisations (batch, buffer) for both PER variants, against
weights computed by hand; CER's forced transitions weighted by their own priority; and the
newest transition's share of the weighted loss being that of any batch member."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from chapter_trl.replay import batch_metrics, make_replay_buffer

ALPHA, BETA, EPS = 0.7, 0.5, 1e-6
EACH_VARIANT_AND_NORM = pytest.mark.parametrize(
    "prioritization,weight_norm",
    [(p, n) for p in ("proportional", "rank") for n in ("batch", "buffer")],
)


def _buffer(strategy, n, delta, **kw):
    rb = make_replay_buffer(strategy, n, 16, alpha=ALPHA, beta=BETA, eps=EPS, **kw)
    rb.extend(TensorDict(x=torch.arange(n, dtype=torch.float32), batch_size=[n]))
    rb.update_priority(torch.arange(n), delta)
    if kw.get("prioritization") == "rank":
        rb.sampler.base.sort() if hasattr(rb.sampler, "base") else rb.sampler.sort()
    return rb


def _raw_weights(delta, prioritization):
    """w_i = (N P(i))^-beta for every stored transition, as the paper defines it."""
    n = len(delta)
    if prioritization == "proportional":
        p = (delta.double() + EPS) ** ALPHA
    else:  # rank 1 = largest |delta|
        rank = torch.empty(n, dtype=torch.float64)
        rank[torch.argsort(-delta)] = torch.arange(1, n + 1, dtype=torch.float64)
        p = rank**-ALPHA
    return (n * p / p.sum()) ** -BETA


@pytest.mark.parametrize("strategy", ["p", "cp"])
@EACH_VARIANT_AND_NORM
def test_weights_follow_the_formula_under_either_norm(strategy, prioritization, weight_norm):
    """Drawn and (under cp) forced transitions alike: w_i = (N P(i))^-beta over the batch's or
    the buffer's largest, one beta for all."""
    torch.manual_seed(0)
    n = 50
    delta = torch.rand(n) * 3 + 0.01
    rb = _buffer(strategy, n, delta, prioritization=prioritization, weight_norm=weight_norm)
    w = _raw_weights(delta, prioritization)
    for _ in range(5):
        batch = rb.sample()
        if strategy == "cp":
            assert batch["index"][-1].item() == n - 1  # the newest, forced
        sampled = w[batch["index"]]
        expected = sampled / (sampled.max() if weight_norm == "batch" else w.max())
        torch.testing.assert_close(batch["priority_weight"].double(), expected, rtol=2e-5, atol=0)
        if weight_norm == "batch":
            assert batch["priority_weight"].max().item() == 1.0


@pytest.mark.parametrize("prioritization", ["proportional", "rank"])
def test_forced_and_drawn_weights_share_the_same_beta_as_it_anneals(prioritization):
    n = 20
    rb = make_replay_buffer(
        "cp",
        n,
        8,
        alpha=1.0,
        beta=0.0,
        beta_steps=4,
        prioritization=prioritization,
        weight_norm="buffer",
    )
    rb.extend(TensorDict(x=torch.arange(n, dtype=torch.float32), batch_size=[n]))
    rb.update_priority(torch.arange(n), torch.linspace(0.1, 2.0, n))
    first = rb.sample()  # beta 0: every weight is 1, the forced one too
    assert torch.equal(first["priority_weight"], torch.ones(8))
    later = rb.sample()  # beta 0.25 for drawn and forced alike
    forced = later["priority_weight"][-1].item()
    if prioritization == "proportional":  # (p_max / p_min)^-beta
        assert forced == pytest.approx(((2.0 + 1e-6) / (0.1 + 1e-6)) ** -0.25, rel=1e-5)
    else:  # (rank / n)^(alpha beta), rank 1
        assert forced == pytest.approx((1 / n) ** 0.25, rel=1e-5)
    assert forced <= later["priority_weight"][:-1].min()  # the largest priority: the least weight


@pytest.mark.parametrize("prioritization", ["proportional", "rank"])
def test_newest_transitions_share_of_the_weighted_loss_is_one_over_batch(prioritization):
    """With the newest transition's priority distributed as a drawn one's (copied from a
    transition drawn by priority) and equal per-sample losses, its share of sum(w_i l_i) is, in
    expectation, that of any batch member: 1/batch size. A constant forced weight of 1.0 beside
    buffer-normalised weights made it most of the loss."""
    torch.manual_seed(2)
    n, batch_size, trials = 2000, 16, 1500  # _buffer: batches of 16
    delta = torch.exp(torch.randn(n) * 2) * 0.05  # spread priorities: small buffer-norm weights
    rb = _buffer("cp", n, delta, prioritization=prioritization, weight_norm="buffer")
    p = (delta.double() + EPS) ** ALPHA
    if prioritization == "rank":
        rank = torch.empty(n, dtype=torch.float64)
        rank[torch.argsort(-delta)] = torch.arange(1, n + 1, dtype=torch.float64)
        p = rank**-ALPHA
    shares, constant_one_shares = [], []
    for _ in range(trials):
        j = torch.multinomial(p / p.sum(), 1).item()
        rb.update_priority(torch.tensor([n - 1]), delta[j : j + 1])
        if prioritization == "rank":
            rb.sampler.base.sort()
        w = rb.sample()["priority_weight"].double()
        shares.append((w[-1] / w.sum()).item())
        constant_one_shares.append((1 / (1 + w[:-1].sum())).item())
    share = np.mean(shares)
    assert share == pytest.approx(1 / batch_size, rel=0.15), share
    # the test has power: a constant forced weight of 1.0 (the old rule) is far off
    assert np.mean(constant_one_shares) > 1.5 / batch_size


def test_batch_metrics_report_the_weights_only_under_per():
    rb = _buffer("p", 30, torch.linspace(0.01, 1.0, 30), weight_norm="buffer")
    batch = rb.sample(16)
    metrics = batch_metrics(batch)
    assert metrics["is_weight_mean"] == pytest.approx(batch["priority_weight"].mean().item())
    assert metrics["is_weight_min"] == pytest.approx(batch["priority_weight"].min().item())
    uniform = make_replay_buffer("c", 30, 16)
    uniform.extend(TensorDict(x=torch.arange(30.0), batch_size=[30]))
    assert batch_metrics(uniform.sample()) == {}


def test_a_batch_of_one_drawn_item_beside_the_forced_one_samples():
    """TorchRL returns a 0-dim weight for a single draw; CER then concatenated it and failed."""
    rb = make_replay_buffer("cp", 10, 2)
    rb.extend(TensorDict(x=torch.arange(10.0), batch_size=[10]))
    batch = rb.sample()
    assert batch.shape == (2,) and batch["priority_weight"].shape == (2,)
    assert batch["index"][-1].item() == 9


def test_bad_weight_norm_is_named():
    with pytest.raises(ValueError, match=r"replay\.weight_norm='max'.*batch, buffer"):
        make_replay_buffer("p", 100, 10, weight_norm="max")


def test_p_runs_log_their_importance_weights(dqn_cfg, tmp_path):
    from chapter_trl.algos.dqn import make_agent
    from chapter_trl.loop import train

    cfg = dqn_cfg(
        "replay.strategy=cp",
        "total_frames=1200",
        "collector.init_random_frames=400",
        "logger.every_updates=50",
    )
    train(cfg, make_agent)
    train_dir = tmp_path / "run" / "logs" / "scalars" / "train"
    rows = [line.split(",") for line in (train_dir / "is_weight_min.csv").read_text().split()]
    means = [line.split(",") for line in (train_dir / "is_weight_mean.csv").read_text().split()]
    assert len(rows) == len(means) == (1200 - 400) // 2 // 50
    assert all(0 < float(m) <= float(a) <= 1 for (_, m), (_, a) in zip(rows, means))
    assert any(float(m) < 1 for _, m in rows)  # batch norm: the batch's max is 1, not every one
