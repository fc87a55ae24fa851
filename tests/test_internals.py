"""The private names chapter_trl reads (``chapter_trl/internals.py``), each checked against the
library's own objects: a release that moves one fails here, by name."""

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import (
    LazyTensorStorage,
    PrioritizedSampler,
    RandomSampler,
    ReplayBuffer,
    TensorDictReplayBuffer,
)
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from chapter_trl import internals
from chapter_trl.algos import dqn
from chapter_trl.algos.base import ConcatMLP
from chapter_trl.envs import make_env
from chapter_trl.envs.tasks import get_task
from chapter_trl.internals import (
    cpu_has_amx,
    hard_update_due,
    param_key,
    priority_weight,
    qvalue_actor_network,
    updater_pairs,
)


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


def _named(name):
    """Run a check, failing with the private name it reads when the library renamed it."""

    class Named:
        def __enter__(self):
            return self

        def __exit__(self, kind, err, tb):
            if kind is not None and issubclass(kind, AttributeError | TypeError):
                pytest.fail(
                    f"chapter_trl.internals.{name}: {err}. A library release renamed a private "
                    "name it reads; follow it there (and only there)."
                )

    return Named()


def _prioritized_buffer(n=5, generator=None):
    sampler = PrioritizedSampler(10, alpha=0.5, beta=0.4, eps=0.0)
    storage = LazyTensorStorage(10)
    rb = TensorDictReplayBuffer(
        storage=storage,
        sampler=sampler,
        batch_size=4,
        priority_key="td_error",
        generator=generator,
    )
    rb.extend(TensorDict(x=torch.arange(float(n)), batch_size=[n]))
    return rb, storage, sampler


def test_a_buffers_storage():
    rb, storage, _ = _prioritized_buffer()
    with _named("buffer_storage"):
        assert internals.buffer_storage(rb) is storage


def test_a_storages_tensordict_and_length():
    _, storage, _ = _prioritized_buffer(n=3)
    with _named("storage_tensordict"):
        td = internals.storage_tensordict(storage)
        assert td.batch_size == torch.Size([10]) and td["x"][:3].tolist() == [0.0, 1.0, 2.0]
    with _named("storage_length"):
        assert internals.storage_length(storage) == 3


def test_the_sum_and_min_trees_hold_priority_to_the_alpha():
    rb, _, sampler = _prioritized_buffer(n=3)
    rb.update_priority(torch.arange(3), torch.tensor([4.0, 1.0, 9.0]))
    with _named("sum_tree"):
        assert internals.sum_tree(sampler).query(0, 3) == pytest.approx(2 + 1 + 3)
        assert internals.sum_tree(sampler)[2] == pytest.approx(3.0)
    with _named("min_tree"):
        assert internals.min_tree(sampler).query(0, 3) == pytest.approx(1.0)
    with _named("empty_sampler"):
        internals.empty_sampler(sampler)
        assert internals.sum_tree(sampler).query(0, 3) == 0


def test_the_segment_tree_classes_are_those_a_prioritized_sampler_holds():
    _, _, sampler = _prioritized_buffer(n=3)
    with _named("segment_tree_classes"):
        classes = internals.segment_tree_classes()
        assert type(internals.sum_tree(sampler)) is classes["SumSegmentTreeFp32"]
        assert type(internals.min_tree(sampler)) is classes["MinSegmentTreeFp32"]


def test_a_samplers_generator_is_the_buffers():
    generator = torch.Generator().manual_seed(0)
    _, _, sampler = _prioritized_buffer(generator=generator)
    with _named("sampler_rng"):
        assert internals.sampler_rng(sampler) is generator
    other = torch.Generator()
    with _named("set_sampler_rng"):
        internals.set_sampler_rng(sampler, other)
        assert internals.sampler_rng(sampler) is other


def test_plain_sample_is_torchrls_sample_draw_for_draw():
    def sample(plain):
        rb = TensorDictReplayBuffer(
            storage=LazyTensorStorage(10), batch_size=4, generator=torch.Generator().manual_seed(3)
        )
        rb.extend(TensorDict(x=torch.arange(10.0), batch_size=[10]))
        with _named("plain_sampling"):
            assert internals.plain_sampling(rb, TensorDictReplayBuffer._sample)
        with _named("plain_sample"):
            out = internals.plain_sample(rb) if plain else rb.sample()
        return out, rb.stats() if hasattr(rb, "stats") else None

    (plain, plain_stats), (torchrls, stats) = sample(True), sample(False)
    assert plain.keys() == torchrls.keys() and (plain == torchrls).all()
    assert plain_stats == stats


def test_a_transform_or_another_sample_method_is_not_plain():
    from torchrl.envs.transforms import RewardScaling

    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10), batch_size=4)
    with _named("plain_sampling"):
        assert not internals.plain_sampling(rb, ReplayBuffer.sample)
        rb.append_transform(RewardScaling(0.0, 1.0))
        assert not internals.plain_sampling(rb, TensorDictReplayBuffer._sample)


def test_tensordict_unchecked_builds_the_tensordict_it_is_given():
    with _named("tensordict_unchecked"):
        td = internals.tensordict_unchecked({"x": torch.zeros(3, 2)}, torch.Size([3]), None)
    assert td.batch_size == torch.Size([3]) and td["x"].shape == (3, 2)


def test_a_state_dicts_metadata():
    flat = torch.nn.Linear(2, 2).state_dict()
    with _named("state_dict_metadata"):
        metadata = internals.state_dict_metadata(flat)
        assert "" in metadata and "version" in metadata[""]
        internals.set_state_dict_metadata(flat, {"": {"version": 7}})
        assert internals.state_dict_metadata(flat) == {"": {"version": 7}}


def test_the_fused_adam_kernel_is_adams_step():
    torch.manual_seed(0)
    mine, ref = torch.randn(5, requires_grad=True), None
    ref = mine.detach().clone().requires_grad_(True)
    grad = torch.randn(5)
    mine.grad, ref.grad = grad.clone(), grad.clone()
    adam = torch.optim.Adam([ref], lr=0.1, fused=True)
    adam.step()
    state = [torch.zeros(5)], [torch.zeros(5)], [torch.tensor(0.0)]
    with _named("foreach_add_"):
        internals.foreach_add_(state[2], 1)
    with _named("fused_adam_"), torch.no_grad():
        internals.fused_adam_(
            [mine],
            [mine.grad],
            *state,
            lr=0.1,
            beta1=0.9,
            beta2=0.999,
            weight_decay=0.0,
            eps=1e-8,
            amsgrad=False,
            maximize=False,
        )
    torch.testing.assert_close(mine.detach(), ref.detach())


def test_the_foreach_ops_are_their_per_tensor_ops():
    a, b = [torch.ones(3), torch.full((2,), 2.0)], [torch.zeros(3), torch.full((2,), 4.0)]
    with _named("foreach_norm"):
        norms = internals.foreach_norm(a)
        assert [float(n) for n in norms] == pytest.approx([3**0.5, 8**0.5])
    with _named("foreach_lerp_"):
        internals.foreach_lerp_(a, b, 0.5)
        assert a[0].tolist() == [0.5] * 3 and a[1].tolist() == [3.0] * 2
    with _named("foreach_mul_"):
        internals.foreach_mul_(a, 2.0)
        assert a[1].tolist() == [6.0] * 2
    with _named("foreach_copy_"):
        internals.foreach_copy_(a, b)
        assert a[0].tolist() == [0.0] * 3


def test_a_fetch_robots_joint_cache():
    pytest.importorskip("gymnasium_robotics")
    import gymnasium as gym

    env = gym.make("FetchReach-v4")
    robot = env.unwrapped
    with _named("robot_joint_cache"):
        utils, joint_names = internals.robot_joint_cache(robot)
        assert hasattr(utils, "robot_get_obs") and "robot0:slide0" in joint_names
    env.close()


@pytest.mark.parametrize("owner,name", internals.HOOKS)
def test_the_hooks_our_subclasses_override_are_torchrls(owner, name):
    instance = {
        "ReplayBuffer": ReplayBuffer(storage=LazyTensorStorage(4)),
        "Sampler": RandomSampler(),
    }
    assert isinstance(instance["Sampler"], Sampler)
    assert hasattr(instance[owner], name), (
        f"TorchRL's {owner} has no {name} any more: chapter_trl's subclasses override it "
        "(chapter_trl.internals.HOOKS)"
    )


@pytest.mark.parametrize("owner,name", internals.COMPILE_DISABLED)
def test_the_compile_disabled_methods_we_unwrap_are_torchrls_and_behave_the_same(owner, name):
    """Our storages and buffers take these TorchRL methods from inside their dynamo wrapper:
    still TorchRL's own function, and a buffer of ours counts and measures as TorchRL's does."""
    from torchrl.data import TensorDictReplayBuffer
    from torchrl.data.replay_buffers.storages import TensorStorage

    from chapter_trl.replay import make_replay_buffer

    cls = {"TensorStorage": TensorStorage, "ReplayBuffer": TensorDictReplayBuffer}[owner]
    wrapped = getattr(cls, name)
    assert internals.dynamo_unwrapped(wrapped) is getattr(wrapped, "__wrapped__", wrapped)
    ours = make_replay_buffer("baseline", capacity=8, batch_size=4)
    theirs = TensorDictReplayBuffer(storage=LazyTensorStorage(8), batch_size=4)
    data = TensorDict({"x": torch.arange(6.0)}, [6])
    for rb in (ours, theirs):
        rb.extend(data)
        rb.sample()
    assert len(ours) == len(theirs) == 6
    assert len(internals.buffer_storage(ours)) == len(internals.buffer_storage(theirs)) == 6
    assert ours.stats() == theirs.stats()  # the counters _increment_counter keeps
    assert ours.stats()["sample_calls"] == 1 and ours.stats()["write_count"] == 6


def test_the_prioritized_samplers_names_the_short_mark_reads_are_torchrls():
    """``write_running_max_priority`` reads a ``PrioritizedSampler``'s running maximum, its
    recompute switch, eps, alpha and both trees, and calls its lazy tree set-up."""
    from torchrl.data import PrioritizedSampler

    sampler = PrioritizedSampler(8, alpha=0.6, beta=0.4)
    for name in ("_max_priority", "_max_priority_within_buffer", "_eps", "_alpha"):
        assert hasattr(sampler, name), f"TorchRL's PrioritizedSampler has no {name} any more"
    assert callable(sampler._maybe_init_from_storage)
    assert not internals.write_running_max_priority(sampler, torch.tensor([0]), None)  # no max yet
    sampler.update_priority(torch.tensor([1]), torch.tensor([2.0]))
    assert internals.write_running_max_priority(sampler, torch.tensor([3]), None)
    assert internals.sum_tree(sampler)[3] == pytest.approx((2.0 + 1e-8) ** 0.6, rel=1e-6)
