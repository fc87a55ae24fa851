"""Environment factories: the TorchRL training env and plain gymnasium envs for evaluation."""

from __future__ import annotations

import gymnasium as gym
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv

from chapter_trl.tasks import Task


def make_gym_env(task: Task) -> gym.Env:
    """A bare gymnasium env for ``task`` (with its time limit), used by the evaluator."""
    return gym.make(task.gym_id, **dict(task.gym_kwargs))


def make_env(task: Task, seed: int, device: str = "cpu") -> TransformedEnv:
    """The TorchRL training env: categorical actions, per-episode return and length.

    Gymnasium's ``terminated``/``truncated`` pass through as TorchRL's ``terminated``/``truncated``;
    the losses bootstrap on ``terminated`` only, so a time-limit cut is not a terminal state.
    """
    base = GymEnv(
        task.gym_id, categorical_action_encoding=True, device=device, **dict(task.gym_kwargs)
    )
    env = TransformedEnv(base, Compose(StepCounter(), RewardSum()))
    env.set_seed(seed)
    return env
