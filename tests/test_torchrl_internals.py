"""The private names of TorchRL that chapter_trl reads (``chapter_trl/algos/torchrl_internals.py``)
checked against TorchRL's own objects: a torchrl release that moves one fails here, by name."""

from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from chapter_trl.algos import dqn
from chapter_trl.algos.base import ConcatMLP
from chapter_trl.algos.torchrl_internals import (
    cpu_has_amx,
    hard_update_due,
    param_key,
    priority_weight,
    qvalue_actor_network,
    updater_pairs,
)
from chapter_trl.envs import make_env
from chapter_trl.envs.tasks import get_task


def _torchrl_loss(dqn_cfg):
    """TorchRL's own DQNLoss (not the lean one) on the recipe's QValueActor."""
    torch.manual_seed(0)
    env = make_env(get_task("CartPole-v1"), seed=0)
    actor = dqn.make_model(dqn_cfg("loss.lean=false"), env)
    return actor, DQNLoss(actor, delay_value=True, action_space=actor.spec, reduction="none")


def _leaves(td):
    return {k: v.data for k, v in td.flatten_keys(".").items()}


def test_qvalue_actor_network_is_the_recipes_mlp(dqn_cfg):
    actor, _ = _torchrl_loss(dqn_cfg)
    mlp = qvalue_actor_network(actor)
    assert isinstance(mlp, ConcatMLP)
    assert {id(p) for p in mlp.parameters()} == {id(p) for p in actor.parameters()}


def test_param_key_names_each_layer_in_the_losss_parameters(dqn_cfg):
    """The lean losses find a layer's weight in the loss's parameter TensorDict by this name."""
    actor, loss = _torchrl_loss(dqn_cfg)
    [(prefix, mlp)] = [(n, m) for n, m in actor.named_modules() if isinstance(m, ConcatMLP)]
    flat = loss.value_network_params.flatten_keys(".")
    linear = [(i, m) for i, m in enumerate(mlp) if isinstance(m, torch.nn.Linear)]
    assert len(linear) == 3
    for i, layer in linear:
        assert torch.equal(flat[param_key(prefix, i, "weight")], layer.weight)
        assert torch.equal(flat[param_key(prefix, i, "bias")], layer.bias)


def test_priority_weight_is_what_the_loss_multiplies_in(dqn_cfg):
    _, loss = _torchrl_loss(dqn_cfg)
    w = torch.rand(8)
    assert torch.equal(priority_weight(loss, TensorDict(priority_weight=w, batch_size=[8])), w)
    assert priority_weight(loss, TensorDict(batch_size=[8])) is None


def test_updater_pairs_are_the_targets_and_the_online_parameters(dqn_cfg):
    """Each pair is (a target tensor of the loss, the online tensor it follows), in place: a
    lerp over the pairs is TorchRL's SoftUpdate.step."""
    _, loss = _torchrl_loss(dqn_cfg)
    updater = SoftUpdate(loss, tau=0.1)
    targets, sources = updater_pairs(updater)
    target_ptrs = {t.data_ptr() for t in _leaves(loss.target_value_network_params).values()}
    online_ptrs = {p.data_ptr() for p in _leaves(loss.value_network_params).values()}
    assert {t.data_ptr() for t in targets} == target_ptrs and len(targets) == len(target_ptrs)
    assert {s.data_ptr() for s in sources} == online_ptrs
    with torch.no_grad():
        for s in sources:
            s.add_(1.0)  # online moves away from the target
    expected = [t + 0.1 * (s - t) for t, s in zip(targets, sources)]
    updater.step()
    for t, e in zip(targets, expected):
        torch.testing.assert_close(t, e)


def test_hard_update_due_says_when_torchrls_hard_update_copies(dqn_cfg):
    _, loss = _torchrl_loss(dqn_cfg)
    updater = HardUpdate(loss, value_network_update_interval=3)
    targets, sources = updater_pairs(updater)
    due, copied = [], []
    for _ in range(7):
        with torch.no_grad():
            sources[0].add_(1.0)
        due.append(hard_update_due(updater))
        updater.step()
        copied.append(torch.equal(targets[0], sources[0]))
    assert due == copied == [False, False, True, False, False, True, False]


def test_cpu_has_amx_reads_the_cpu_flags():
    flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else None
    assert isinstance(cpu_has_amx(), bool)
    if flags is not None:
        assert cpu_has_amx() == ("amx_tile" in flags.split())
