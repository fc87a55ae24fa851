"""How often MountainCarContinuous-v0 reaches the flag (x >= 0.45) under exploration noise alone,
the actor's action held at 0 (where the study's DDPG runs of the cell stayed): TorchRL's
Ornstein-Uhlenbeck form (theta 0.15, dt 1e-2, reset each episode) at rl-baselines3-zoo's sigma
0.5 and at 0.05 (a tenth: the scale TorchRL's module was left at before 2026-12-18; the
collector also dropped its state then, so the noise runs actually had was smaller still), and
Gaussian noise of 0.1 (ddpg.yaml's default). A policy that never sees the flag's reward has
nothing to learn from: this is why the cell needs the zoo's noise.

Also what HER does to the goal version's batches under that noise (``her_successes``): 22% of
every batch (28% of the relabelled transitions, 20 episodes) earns the flag's +100 and
terminates from the first update on, against none of the original transitions: the critic's
targets carry the flag's reward from the start.

    python experiments/mcc_exploration.py [episodes]   (one JSON line; ~30 s for 1,000 on one core)
"""

import json
import sys

import gymnasium as gym
import numpy as np

from chapter_trl.envs.goals import MountainCarContinuousGoal


def noise_episode(env, rng, kind: str, sigma: float, reset_seed: int) -> tuple[np.ndarray, bool]:
    """One episode under the noise alone: (the car's positions, first to last; reached the
    flag?)."""
    obs, _ = env.reset(seed=reset_seed)
    noise, done, terminated, xs = 0.0, False, False, [obs[0]]
    while not done:
        if kind == "ou":
            noise += 0.15 * (0.0 - noise) * 1e-2 + sigma * np.sqrt(1e-2) * rng.normal()
        else:
            noise = sigma * rng.normal()
        action = np.clip([noise], -1.0, 1.0).astype(np.float32)
        obs, _, terminated, truncated, _ = env.step(action)
        xs.append(obs[0])
        done = terminated or truncated
    return np.array(xs), bool(terminated)


def episodes_reaching_the_flag(kind: str, sigma: float, episodes: int, seed: int = 0) -> int:
    env = gym.make("MountainCarContinuous-v0")
    rng = np.random.default_rng(seed)
    return sum(
        noise_episode(env, rng, kind, sigma, seed * 10_000 + episode)[1]
        for episode in range(episodes)
    )


def her_successes(episodes: int, her_k: int = 4, seed: int = 0) -> dict[str, float]:
    """What HER ("future", ``her_k`` relabelled goals per original, so a fraction k / (k + 1) of
    the batch relabelled) gives the critic of MountainCarContinuous-v0-goal at the start, when
    the actor's action is still about 0 and the zoo's OU 0.5 moves the car: the fraction of
    relabelled transitions, and of original ones, whose next position is within the cell's
    tolerance (0.075) of their goal, i.e. that earn +100 and terminate. A relabelled goal is the
    position after a uniform step of [t, last] of the same episode (``replay/her.py``)."""
    env = gym.make("MountainCarContinuous-v0")
    rng = np.random.default_rng(seed)
    tol, eval_goal = MountainCarContinuousGoal.goals.tol, MountainCarContinuousGoal.EVAL_GOAL
    relabelled, original = [], []
    for episode in range(episodes):
        xs, _ = noise_episode(env, rng, "ou", 0.5, seed * 10_000 + episode)
        nxt = xs[1:]
        goals = nxt[rng.integers(np.arange(len(nxt)), len(nxt))]  # a future step's position
        relabelled.append(np.abs(nxt - goals) <= tol)
        original.append(np.abs(nxt - eval_goal) <= tol)
    share = float(np.mean(np.concatenate(relabelled)))
    return {
        "relabelled_success": round(share, 4),
        "original_success": round(float(np.mean(np.concatenate(original))), 6),
        "batch_success": round(share * her_k / (her_k + 1), 4),
    }


def main() -> None:
    episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    noises = (("ou", 0.5), ("ou", 0.05), ("gaussian", 0.1))
    reached = {f"{k}_{s}": episodes_reaching_the_flag(k, s, episodes) for k, s in noises}
    her_episodes = max(1, episodes // 50)
    her = her_successes(her_episodes)
    print(
        json.dumps(
            {
                "task": "MountainCarContinuous-v0",
                "episodes": episodes,
                "reached": reached,
                "her_future_k4": {"episodes": her_episodes, **her},
            }
        )
    )


if __name__ == "__main__":
    main()
