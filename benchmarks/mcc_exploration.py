"""How often MountainCarContinuous-v0 reaches the flag (x >= 0.45) under exploration noise alone,
the actor's action held at 0 (where the study's DDPG runs of the cell stayed): TorchRL's
Ornstein-Uhlenbeck form (theta 0.15, dt 1e-2, reset each episode) at rl-baselines3-zoo's sigma
0.5 and at 0.05 (a tenth: the scale TorchRL's module was left at before 2026-12-18; the
collector also dropped its state then, so the noise runs actually had was smaller still), and
Gaussian noise of 0.1 (ddpg.yaml's default). A policy that never sees the flag's reward has
nothing to learn from: this is why the cell needs the zoo's noise.

    python benchmarks/mcc_exploration.py [episodes]   (one JSON line; ~25 s for 1,000 on one core)
"""

import json
import sys

import gymnasium as gym
import numpy as np


def episodes_reaching_the_flag(kind: str, sigma: float, episodes: int, seed: int = 0) -> int:
    env = gym.make("MountainCarContinuous-v0")
    rng = np.random.default_rng(seed)
    reached = 0
    for episode in range(episodes):
        env.reset(seed=seed * 10_000 + episode)
        noise, done, terminated = 0.0, False, False
        while not done:
            if kind == "ou":
                noise += 0.15 * (0.0 - noise) * 1e-2 + sigma * np.sqrt(1e-2) * rng.normal()
            else:
                noise = sigma * rng.normal()
            action = np.clip([noise], -1.0, 1.0).astype(np.float32)
            _, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
        reached += bool(terminated)
    return reached


def main() -> None:
    episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    noises = (("ou", 0.5), ("ou", 0.05), ("gaussian", 0.1))
    reached = {f"{k}_{s}": episodes_reaching_the_flag(k, s, episodes) for k, s in noises}
    print(
        json.dumps({"task": "MountainCarContinuous-v0", "episodes": episodes, "reached": reached})
    )


if __name__ == "__main__":
    main()
