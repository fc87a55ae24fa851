"""Every private name of TorchRL (and of torch) that the lean losses and the fast policy read,
in one place, so that a torchrl release that moves one breaks here, named, and in
``tests/test_torchrl_internals.py``, which checks each against TorchRL's own objects.

The lean losses subclass TorchRL's ``DQNLoss``, ``DDPGLoss`` and ``TD3Loss`` and its target
updaters; TorchRL has no public way to reach what they need: the PER weight a loss applies, the
(target, source) tensors an updater pairs, whether a hard update copies on this step, the MLP
inside a ``QValueActor``, and how a loss's parameter TensorDict names a module's weights.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn


def priority_weight(loss, td: TensorDictBase) -> torch.Tensor | None:
    """The importance weight a TorchRL loss multiplies into its per-sample loss (None when the
    loss does not use them or the batch has none): ``LossModule._maybe_get_priority_weight``."""
    return loss._maybe_get_priority_weight(td)


def updater_pairs(updater) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """(targets, sources) of a TorchRL target updater, as flat lists of plain tensors: its
    ``_sources`` (online parameters by name) and ``_targets`` (``target_<name>``)."""
    targets, sources = [], []
    for key, source in updater._sources.items():
        target = updater._targets.get(f"target_{key}")
        for leaf, value in source.flatten_keys(".").items():
            targets.append(target.flatten_keys(".")[leaf].data)
            sources.append(value.data)
    return targets, sources


def hard_update_due(updater) -> bool:
    """Whether TorchRL's ``HardUpdate`` copies on this ``step`` (its ``_copy_due``)."""
    return updater._copy_due


def qvalue_actor_network(actor) -> nn.Module:
    """The network inside a TorchRL ``QValueActor``: its first module (a ``TensorDictModule``)
    holds it."""
    return actor.module[0].module


def param_key(prefix: str, index: int, name: str) -> str:
    """How a TorchRL loss's parameter TensorDict (``from_module``, flattened with ".") names the
    ``name`` ("weight", "bias") of layer ``index`` of the submodule at ``prefix``."""
    return f"{prefix}.{index}.{name}"


def cpu_has_amx() -> bool:
    """Whether this CPU has AMX tiles (bfloat16 matmul units): torch's
    ``torch.cpu._is_amx_tile_supported``."""
    return torch.cpu._is_amx_tile_supported()
