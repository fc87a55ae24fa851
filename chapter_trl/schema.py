"""The recipes' config schema: the type of every key, so that a wrong type fails when hydra
composes the config, naming the key, the value and the type (``total_frames=abc``: "Value 'abc'
of type 'str' could not be converted to Integer, full_key: total_frames").

Types only: every field is MISSING here and its value comes from the yaml files in
``chapter_trl/conf`` (one place for defaults). Ranges and choices are checked by
``chapter_trl.config.validate`` before training. The schemas are registered in hydra's
ConfigStore as ``dqn_schema`` and ``ddpg_schema``, first in each recipe's defaults list.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING

# Optional[...] rather than X | None: OmegaConf reads these annotations at run time.


@dataclass
class Collector:
    frames_per_batch: int = MISSING
    init_random_frames: int = MISSING
    n_envs: int = MISSING


@dataclass
class Replay:
    strategy: str = MISSING
    capacity: int = MISSING
    batch_size: int = MISSING
    storage: str = MISSING
    alpha: float = MISSING
    beta: float = MISSING
    beta_final: float = MISSING
    beta_steps: int | None = MISSING
    eps: float = MISSING
    prioritization: str = MISSING
    weight_norm: str = MISSING
    n_latest: int = MISSING
    her_strategy: str = MISSING
    her_k: int = MISSING
    her_mode: str = MISSING
    sampler: Any | None = MISSING  # a {_target_: ...} spec
    transforms: list[Any] = MISSING


@dataclass
class Eval:
    every_episodes: int = MISSING
    every_frames: int | None = MISSING
    episodes: int = MISSING
    confirm_episodes: int = MISSING


@dataclass
class Wandb:
    mode: str = MISSING
    project: str = MISSING
    group: str | None = MISSING
    tags: list[str] = MISSING


@dataclass
class Logger:
    every_updates: int = MISSING
    progress: bool = MISSING
    wandb: Wandb = field(default_factory=Wandb)


@dataclass
class Checkpoint:
    every_frames: int = MISSING
    keep_final: bool = MISSING


@dataclass
class Common:
    task: str = MISSING
    total_frames: int = MISSING
    seed: int = MISSING
    device: str = MISSING
    num_threads: int = MISSING
    run_dir: str | None = MISSING
    resume: str | None = MISSING
    stop_on_convergence: bool = MISSING
    tuned: str = MISSING
    collector: Collector = field(default_factory=Collector)
    replay: Replay = field(default_factory=Replay)
    eval: Eval = field(default_factory=Eval)
    logger: Logger = field(default_factory=Logger)
    checkpoint: Checkpoint = field(default_factory=Checkpoint)


# --- DQN --------------------------------------------------------------------------------------
@dataclass
class DQNNetwork:
    hidden: list[int] = MISSING


@dataclass
class DQNOptim:
    lr: float = MISSING
    max_grad_norm: float | None = MISSING
    utd: float = MISSING


@dataclass
class DQNLoss:
    lean: bool = MISSING
    matmul_precision: str = MISSING
    gamma: float = MISSING
    double_dqn: bool = MISSING
    loss_function: str = MISSING


@dataclass
class DQNTarget:
    type: str = MISSING
    hard_every: int = MISSING
    tau: float = MISSING


@dataclass
class EpsilonGreedy:
    eps_init: float = MISSING
    eps_end: float = MISSING
    annealing_frames: int = MISSING


@dataclass
class DQNConfig(Common):
    network: DQNNetwork = field(default_factory=DQNNetwork)
    optim: DQNOptim = field(default_factory=DQNOptim)
    loss: DQNLoss = field(default_factory=DQNLoss)
    target: DQNTarget = field(default_factory=DQNTarget)
    exploration: EpsilonGreedy = field(default_factory=EpsilonGreedy)


# --- DDPG / TD3 -------------------------------------------------------------------------------
@dataclass
class DDPGNetwork:
    hidden: list[int] = MISSING
    normalize_inputs: bool = MISSING


@dataclass
class DDPGOptim:
    lr_actor: float = MISSING
    lr_critic: float = MISSING
    max_grad_norm: float | None = MISSING
    utd: float = MISSING


@dataclass
class DDPGLoss:
    lean: bool = MISSING
    matmul_precision: str = MISSING
    gamma: float = MISSING
    loss_function: str = MISSING


@dataclass
class SoftTarget:
    type: str = MISSING
    tau: float = MISSING


@dataclass
class TD3:
    policy_noise: float = MISSING
    noise_clip: float = MISSING
    policy_delay: int = MISSING


@dataclass
class ActionNoise:
    noise: str = MISSING
    sigma_init: float = MISSING
    sigma_end: float = MISSING
    annealing_frames: int = MISSING


@dataclass
class DDPGConfig(Common):
    algo: str = MISSING
    network: DDPGNetwork = field(default_factory=DDPGNetwork)
    optim: DDPGOptim = field(default_factory=DDPGOptim)
    loss: DDPGLoss = field(default_factory=DDPGLoss)
    target: SoftTarget = field(default_factory=SoftTarget)
    td3: TD3 = field(default_factory=TD3)
    exploration: ActionNoise = field(default_factory=ActionNoise)


def register() -> None:
    """Put the schemas in hydra's ConfigStore (idempotent), for the recipes' defaults lists."""
    from hydra.core.config_store import ConfigStore

    store = ConfigStore.instance()
    store.store(name="dqn_schema", node=DQNConfig)
    store.store(name="ddpg_schema", node=DDPGConfig)
