"""Environment factories: the TorchRL training env and plain gymnasium envs for evaluation."""

from __future__ import annotations

import gymnasium as gym
from torchrl.envs import (
    Compose,
    GymWrapper,
    InitTracker,
    RewardSum,
    StepCounter,
    TransformedEnv,
)


def make_gym_env(task) -> gym.Env:
    """A bare gymnasium env for ``task`` (with its time limit), used by the evaluator."""
    if task.factory is not None:
        return task.factory(**dict(task.gym_kwargs))
    return gym.make(task.gym_id, **dict(task.gym_kwargs))


def make_env(task, seed: int, device: str = "cpu") -> TransformedEnv:
    """The TorchRL training env: categorical actions, per-episode return and length.

    Gymnasium's ``terminated``/``truncated`` pass through as TorchRL's ``terminated``/``truncated``;
    the losses bootstrap on ``terminated`` only, so a time-limit cut is not a terminal state.
    Goal tasks' dict observations become ``observation``, ``achieved_goal``, ``desired_goal``.
    """
    base = GymWrapper(make_gym_env(task), categorical_action_encoding=True, device=device)
    # InitTracker: Ornstein-Uhlenbeck noise resets at episode starts
    env = TransformedEnv(base, Compose(StepCounter(), RewardSum(), InitTracker()))
    env.set_seed(seed)
    return env
