"""The lean losses compute what TorchRL's losses compute: losses, TD errors, gradients, targets."""

import copy

import pytest
import torch
from tensordict import TensorDict

from chapter_trl.algos import ddpg, dqn
from chapter_trl.algos.lean import (
    ForeachHardUpdate,
    ForeachSoftUpdate,
    LeanDDPGLoss,
    LeanDQNLoss,
    LeanTD3Loss,
)
from chapter_trl.envs import make_env
from chapter_trl.envs.tasks import get_task

B = 32


def _pair(cfg_factory, algo, overrides, task, precision="float32"):
    """The same agent twice (same seed: same weights), lean and TorchRL's; targets moved away
    from the online weights by the same noise in both, so the target terms are tested too."""
    env = make_env(get_task(task), seed=0)
    agents = []
    for lean in (True, False):
        torch.manual_seed(0)
        cfg = cfg_factory(f"task={task}", f"loss.lean={lean}", *overrides)
        cfg.loss.matmul_precision = precision if lean else "float32"
        agent = algo.make_agent(cfg, env)
        gen = torch.Generator().manual_seed(1)
        for name, buf in sorted(agent.loss.named_buffers()):
            if name.startswith("target_") and name.endswith(("weight", "bias")):
                buf.add_(0.1 * torch.randn(buf.shape, generator=gen))
        agents.append(agent)
    return agents, env


def _batch(env, weights: bool, seed=2):
    g = torch.Generator().manual_seed(seed)
    obs = {
        k: torch.randn((B, *env.observation_spec[k].shape), generator=g)
        for k in env.observation_spec.keys()
        if k in ("observation", "achieved_goal", "desired_goal")
    }
    spec = env.action_spec
    if spec.dtype == torch.int64:
        action = torch.randint(spec.space.n, (B,), generator=g)
    else:
        low, high = spec.space.low, spec.space.high
        action = low + (high - low) * torch.rand((B, *spec.shape), generator=g)
    nxt = {k: v + 0.1 * torch.randn(v.shape, generator=g) for k, v in obs.items()}
    terminated = torch.rand(B, 1, generator=g) < 0.3
    td = TensorDict(
        {
            **obs,
            "action": action,
            "next": {
                **nxt,
                "reward": torch.randn(B, 1, generator=g),
                "terminated": terminated,
                "truncated": torch.zeros(B, 1, dtype=torch.bool),
                "done": terminated.clone(),
            },
        },
        [B],
    )
    if weights:
        td["priority_weight"] = torch.rand(B, generator=g) + 0.1
    return td


def _run(agent, batch, terms, seed=3):
    """Loss terms, gradients (one per trainable parameter) and TD errors of one forward."""
    td = batch.clone()
    torch.manual_seed(seed)  # TD3's target smoothing noise
    out = agent.loss(td)
    params = [p for p in agent.loss.parameters() if p.requires_grad]
    for p in params:
        p.grad = None
    sum(out[k].mean() for k in terms).backward()
    grads = [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in params]
    return {k: out[k].detach() for k in terms}, grads, td["td_error"].reshape(-1)


def _compare(agents, batch, terms):
    (lean, g_lean, p_lean), (ref, g_ref, p_ref) = (_run(a, batch, terms) for a in agents)
    for k in terms:
        assert lean[k].shape == ref[k].shape, k
        torch.testing.assert_close(lean[k], ref[k], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(p_lean, p_ref, rtol=1e-5, atol=1e-6)
    assert len(g_lean) == len(g_ref)
    assert any(g.abs().sum() > 0 for g in g_lean)
    for a, b in zip(g_lean, g_ref):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("weights", [False, True], ids=["uniform", "per-weights"])
@pytest.mark.parametrize(
    "overrides",
    [
        (),
        ("loss.double_dqn=true",),
        ("loss.loss_function=l2",),
        ("task=BitFlip-6",),  # goal task: observation and desired goal
    ],
    ids=["dqn", "double", "l2", "goal"],
)
def test_dqn_matches_torchrl(dqn_cfg, overrides, weights):
    task = "BitFlip-6" if "task=BitFlip-6" in overrides else "CartPole-v1"
    overrides = tuple(o for o in overrides if not o.startswith("task="))
    (lean, ref), env = _pair(dqn_cfg, dqn, overrides, task)
    assert isinstance(lean.loss, LeanDQNLoss) and not isinstance(ref.loss, LeanDQNLoss)
    _compare((lean, ref), _batch(env, weights), ["loss"])


@pytest.mark.parametrize("precision", ["float32", "openblas"])
@pytest.mark.parametrize("weights", [False, True], ids=["uniform", "per-weights"])
@pytest.mark.parametrize("task", ["Pendulum-v1", "Pendulum-v1-goal"])
def test_ddpg_matches_torchrl(ddpg_cfg, task, weights, precision):
    """``openblas``: the hidden layers' matmuls in numpy's OpenBLAS, the same losses and
    gradients as TorchRL's in torch's BLAS (to float32 rounding)."""
    (lean, ref), env = _pair(
        ddpg_cfg, ddpg, ("network.normalize_inputs=true",), task, precision=precision
    )
    assert lean.loss._low == (None if precision == "float32" else "openblas")
    b = _batch(env, False)
    seen = b.select(*(k for k in b.keys() if k != "action" and k != "next")).apply(
        lambda x: 3 + 2 * x
    )
    for agent in (lean, ref):  # non-trivial input statistics, the same in both
        agent.observe(seen)
    assert isinstance(lean.loss, LeanDDPGLoss)
    _compare((lean, ref), _batch(env, weights), ["loss_actor", "loss_value"])


@pytest.mark.parametrize("weights", [False, True], ids=["uniform", "per-weights"])
def test_td3_matches_torchrl_and_skips_the_delayed_actor(ddpg_cfg, weights):
    (lean, ref), env = _pair(ddpg_cfg, ddpg, ("algo=td3", "td3.policy_delay=2"), "Pendulum-v1")
    assert isinstance(lean.loss, LeanTD3Loss)
    batch = _batch(env, weights)
    _compare((lean, ref), batch, ["loss_actor", "loss_qvalue"])  # call 0: actor due
    assert "loss_actor" not in lean.loss(batch.clone()).keys()  # call 1: not due
    _compare((lean, ref), batch, ["loss_actor", "loss_qvalue"])  # call 2: due again
    state = lean.loss.state_dict()
    lean.loss._calls = 0
    lean.loss.load_state_dict(state)
    assert lean.loss._calls == 3


def test_foreach_target_updates_match_torchrl(ddpg_cfg, dqn_cfg):
    from torchrl.objectives import HardUpdate, SoftUpdate

    for cfg, algo, task, cls, ref_cls, kw in [
        (ddpg_cfg, ddpg, "Pendulum-v1", ForeachSoftUpdate, SoftUpdate, {"tau": 0.1}),
        (
            dqn_cfg,
            dqn,
            "CartPole-v1",
            ForeachHardUpdate,
            HardUpdate,
            {"value_network_update_interval": 3},
        ),
    ]:
        env = make_env(get_task(task), seed=0)
        losses = []
        for updater_cls in (cls, ref_cls):
            torch.manual_seed(0)
            loss = algo.make_agent(cfg(f"task={task}"), env).loss
            updater = updater_cls(loss, **kw)
            gen = torch.Generator().manual_seed(1)
            for _ in range(7):
                for p in loss.parameters():
                    p.data.add_(torch.randn(p.shape, generator=gen))
                updater.step()
            losses.append(dict(loss.named_buffers()))
        targets = [k for k in losses[0] if k.startswith("target_")]
        assert targets
        for k in targets:
            torch.testing.assert_close(losses[0][k], losses[1][k])


@pytest.mark.parametrize(
    "recipe,algo,overrides,task,terms",
    [
        ("dqn", dqn, (), "CartPole-v1", ["loss"]),
        ("ddpg", ddpg, (), "Pendulum-v1", ["loss_actor", "loss_value"]),
        ("ddpg", ddpg, ("algo=td3",), "Pendulum-v1", ["loss_actor", "loss_qvalue"]),
    ],
    ids=["dqn", "ddpg", "td3"],
)
def test_bfloat16_matmuls_change_gradients_far_less_than_the_minibatch_does(
    recipe, algo, overrides, task, terms, dqn_cfg, ddpg_cfg
):
    """loss.matmul_precision=bfloat16 rounds the hidden layers' matmul inputs (8 mantissa bits,
    float32 accumulation). Losses and TD errors stay within 1% of float32's, and each gradient
    moves by under a fifth of what drawing another minibatch of the same size moves it."""
    cfg = dqn_cfg if recipe == "dqn" else ddpg_cfg
    (lean, ref), env = _pair(cfg, algo, overrides, task, precision="bfloat16")
    assert lean.loss._low is torch.bfloat16
    batch, other = _batch(env, True, seed=B), _batch(env, True, seed=B + 1)
    (low, g_low, p_low), (f32, g_f32, p_f32) = (_run(a, batch, terms) for a in (lean, ref))
    _, g_other, _ = _run(ref, other, terms)
    for k in terms:
        assert (low[k] - f32[k]).norm() <= 0.01 * f32[k].norm(), k
    assert (p_low - p_f32).norm() <= 0.01 * p_f32.norm()
    for a, b, c in zip(g_low, g_f32, g_other):
        if b.abs().sum() > 0:
            assert (a - b).norm() <= 0.2 * (c - b).norm()


def test_fused_adam_and_clip_match_torch_over_steps_and_a_reload():
    from chapter_trl.algos.base import FusedAdam, clip_grad_norm

    def net():
        torch.manual_seed(0)
        return torch.nn.Sequential(torch.nn.Linear(4, 32), torch.nn.ReLU(), torch.nn.Linear(32, 2))

    ours, ref = net(), net()
    opt, ref_opt = FusedAdam(ours.parameters(), lr=1e-2), torch.optim.Adam(ref.parameters(), 1e-2)
    gen = torch.Generator().manual_seed(1)
    for step in range(6):
        x = torch.randn(16, 4, generator=gen)
        for model, o in ((ours, opt), (ref, ref_opt)):
            o.zero_grad()
            (model(x) ** 2).sum().mul(100).backward()
        clip_grad_norm(list(ours.parameters()), 1.0)
        torch.nn.utils.clip_grad_norm_(ref.parameters(), 1.0)
        for a, b in zip(ours.parameters(), ref.parameters()):
            torch.testing.assert_close(a.grad, b.grad)
        opt.step()
        ref_opt.step()
        if step == 2:  # a reloaded optimizer continues from its saved state
            opt = FusedAdam(ours.parameters(), lr=1e-2)
            opt.load_state_dict(copy.deepcopy(ref_opt.state_dict()))  # as from a checkpoint
    for a, b in zip(ours.parameters(), ref.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("recipe", ["dqn", "ddpg", "td3"])
def test_a_lean_loss_refuses_an_estimator_it_does_not_mirror(recipe, dqn_cfg, ddpg_cfg):
    """TorchRL's loss takes TD(1); the lean one, which computes TD(0) targets, refuses it
    (it used to return another loss without a word)."""
    from torchrl.objectives.utils import ValueEstimators

    from chapter_trl.algos import ddpg, dqn
    from chapter_trl.envs import make_env
    from chapter_trl.envs.tasks import get_task

    make = dqn_cfg if recipe == "dqn" else ddpg_cfg
    extra = [] if recipe == "dqn" else [f"algo={recipe}", "task=Pendulum-v1"]
    algo = dqn if recipe == "dqn" else ddpg
    for lean in (True, False):
        cfg = make(f"loss.lean={str(lean).lower()}", *extra)
        agent = algo.make_agent(cfg, make_env(get_task(cfg.task), 0))
        if lean:
            with pytest.raises(NotImplementedError, match="TD\\(0\\) value estimator only"):
                agent.loss.make_value_estimator(ValueEstimators.TD1, gamma=0.9)
            agent.loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)  # mirrored
        else:
            agent.loss.make_value_estimator(ValueEstimators.TD1, gamma=0.9)


@pytest.mark.parametrize(
    "layer,width_in,width_out", [("linear", 400, 300), ("narrow_linear", 3, 400)]
)
def test_openblas_linear_is_torchs_linear_forward_and_backward(layer, width_in, width_out):
    """The OpenBLAS layer (a hidden one) and the narrow-input one (DDPG's first) against
    ``torch.nn.functional.linear``: output and all three gradients, with a non-contiguous
    incoming gradient; numpy's OpenBLAS held to one thread."""
    from chapter_trl.algos import openblas

    if not openblas.available():
        pytest.skip("numpy's BLAS is not an OpenBLAS")
    openblas.set_threads(1)
    assert openblas.threads() == 1
    g = torch.Generator().manual_seed(0)
    shapes = ((256, width_in), (width_out, width_in), (width_out,))
    x, w, b = (torch.randn(s, generator=g) for s in shapes)
    grad = torch.randn(width_out, 256, generator=g).T  # a transposed (non-contiguous) gradient
    outs = []
    for f in (getattr(openblas, layer), torch.nn.functional.linear):
        xs, ws, bs = (t.clone().requires_grad_() for t in (x, w, b))
        y = f(xs, ws, bs)
        y.backward(grad)
        outs.append((y.detach(), xs.grad, ws.grad, bs.grad))
    for mine, theirs in zip(*outs):
        torch.testing.assert_close(mine, theirs, rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize(
    "precision,amx,vendor,expected",
    [
        ("auto", True, "GenuineIntel", torch.bfloat16),
        ("auto", False, "AuthenticAMD", "openblas"),
        ("auto", False, "GenuineIntel", None),  # MKL: not measured against OpenBLAS there
        ("float32", False, "AuthenticAMD", None),
        ("openblas", True, "GenuineIntel", "openblas"),
        ("bfloat16", False, "AuthenticAMD", torch.bfloat16),
    ],
)
def test_matmul_precision_auto_picks_by_cpu(monkeypatch, precision, amx, vendor, expected):
    from chapter_trl.algos import lean

    monkeypatch.setattr(lean, "cpu_has_amx", lambda: amx)
    monkeypatch.setattr(lean, "cpu_vendor", lambda: vendor)
    assert lean.matmul_mode(precision, "cpu") == expected
    assert lean.matmul_mode("auto", "cuda") is None


def test_a_lean_loss_refuses_a_set_up_it_does_not_mirror(dqn_cfg, ddpg_cfg):
    """Per-sample losses, a tanh-ended actor, a critic reading (inputs, action): what the lean
    losses mirror. Anything else is refused when the loss is made, naming it."""
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torchrl.modules import ValueOperator

    from chapter_trl.algos import ddpg, dqn
    from chapter_trl.algos.lean import LeanDDPGLoss, LeanDQNLoss, LeanTD3Loss
    from chapter_trl.envs import make_env
    from chapter_trl.envs.tasks import get_task

    cfg = dqn_cfg()
    actor = dqn.make_model(cfg, make_env(get_task(cfg.task), 0))
    with pytest.raises(NotImplementedError, match='LeanDQNLoss .* reduction="none"'):
        LeanDQNLoss(actor, action_space=actor.spec, reduction="mean")
    LeanDQNLoss(actor, action_space=actor.spec, reduction="none")  # mirrored

    cfg = ddpg_cfg("task=Pendulum-v1")
    env = make_env(get_task(cfg.task), 0)
    actor, critic = ddpg.make_actor(cfg, env), ddpg.make_critic(cfg, env)
    for loss in (LeanDDPGLoss, LeanTD3Loss):
        kw = {"action_spec": env.action_spec} if loss is LeanTD3Loss else {}
        with pytest.raises(NotImplementedError, match='reduction="none"'):
            loss(actor, critic, reduction="mean", **kw)
        untanhed = TensorDictSequential(
            actor[0], TensorDictModule(torch.nn.Identity(), ["action_param"], ["action"])
        )
        with pytest.raises(NotImplementedError, match="TanhModule ending the actor"):
            loss(untanhed, critic, reduction="none", **kw)
        swapped = ValueOperator(critic.module, in_keys=["action", "observation"])
        with pytest.raises(NotImplementedError, match="critic that reads the actor's inputs"):
            loss(actor, swapped, reduction="none", **kw)
        loss(actor, critic, reduction="none", **kw)  # mirrored
