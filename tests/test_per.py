"""PER: sampling frequencies, importance weights, max priority for new items, beta schedule."""

import pytest
import torch
from tensordict import TensorDict

from chapter_trl.replay import make_replay_buffer
from tests.helpers.replay_data import chi2_critical


def _filled(n, capacity=None, **kw):
    rb = make_replay_buffer("p", capacity or n, 4, **kw)
    rb.extend(TensorDict(x=torch.arange(n, dtype=torch.float32), batch_size=[n]))
    return rb


def test_sampling_frequencies_match_priorities_to_the_alpha():
    torch.manual_seed(0)
    n, alpha, eps = 40, 0.6, 1e-6
    rb = _filled(n, alpha=alpha, eps=eps)
    delta = torch.rand(n) * 5
    rb.update_priority(torch.arange(n), delta)
    counts = torch.zeros(n)
    draws = 0
    for _ in range(400):
        idx = rb.sample(500)["index"]
        counts += torch.bincount(idx, minlength=n)
        draws += 500
    p = (delta + eps) ** alpha
    expected = draws * p / p.sum()
    chi2 = ((counts - expected) ** 2 / expected).sum().item()
    assert chi2 < chi2_critical(n - 1), chi2
    # and the test has power: uniform expectations are rejected
    uniform = torch.full((n,), draws / n)
    assert ((counts - uniform) ** 2 / uniform).sum().item() > 10 * chi2_critical(n - 1)


def test_importance_weights_follow_the_formula():
    torch.manual_seed(1)
    n, alpha, beta = 30, 0.7, 0.5
    rb = _filled(n, capacity=64, alpha=alpha, beta=beta)
    delta = torch.rand(n) + 0.1
    rb.update_priority(torch.arange(n), delta)
    batch = rb.sample(256)
    p = (delta.double() + 1e-6) ** alpha
    prob = p / p.sum()
    w = (n * prob) ** -beta
    expected = (w / w.max())[batch["index"]]
    torch.testing.assert_close(batch["priority_weight"].double(), expected, rtol=1e-4, atol=1e-6)


def test_new_items_get_the_max_priority_seen():
    rb = _filled(10, capacity=20)
    rb.update_priority(torch.arange(10), torch.linspace(0.1, 3.0, 10))
    rb.update_priority(torch.tensor([2]), torch.tensor([0.5]))  # max stays 3.0
    rb.extend(TensorDict(x=torch.ones(2), batch_size=[2]))
    tree = rb.sampler._sum_tree
    assert tree[10] == pytest.approx((3.0 + 1e-6) ** 0.6, rel=1e-5)
    assert tree[11] == pytest.approx(tree[9], rel=1e-6)


def test_beta_anneals_linearly_to_one():
    rb = _filled(10, beta=0.4, beta_steps=10)
    betas = []
    for _ in range(12):
        rb.sample(4)
        betas.append(rb.sampler.beta)
    assert betas[4] == pytest.approx(0.4 + 0.6 * 5 / 10)
    assert betas[9] == pytest.approx(1.0) and betas[-1] == pytest.approx(1.0)


@pytest.mark.parametrize(
    "kw,named",
    [
        ({"alpha": -0.1}, "replay.alpha=-0.1"),
        ({"beta": 1.5}, "replay.beta=1.5"),
        ({"beta": -0.2}, "replay.beta=-0.2"),
        ({"beta_final": 2.0}, "replay.beta_final=2.0"),
    ],
)
def test_bad_per_values_are_named(kw, named):
    with pytest.raises(ValueError, match=named.replace(".", r"\.")):
        make_replay_buffer("p", 100, 10, **kw)
