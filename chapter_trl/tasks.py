"""The task table: every task a recipe can run, by name, with its convergence threshold.

One table answers "which env, which action kind, when is it solved, does it have goals", so
configs are checked against it before anything is built.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Task:
    name: str
    gym_id: str
    action: str  # "discrete" (DQN) or "continuous" (DDPG/TD3)
    threshold: float  # mean eval return at which the task counts as solved
    goal: bool = False  # has achieved/desired goals, so HER applies
    gym_kwargs: tuple[tuple[str, object], ...] = ()  # extra gymnasium.make arguments
    note: str = ""


TASKS: dict[str, Task] = {
    t.name: t
    for t in [
        Task("CartPole-v1", "CartPole-v1", "discrete", 475.0),
        Task("Acrobot-v1", "Acrobot-v1", "discrete", -100.0),
        Task("MountainCar-v0", "MountainCar-v0", "discrete", -110.0),
        Task("LunarLander-v3", "LunarLander-v3", "discrete", 200.0),
        Task(
            "Pendulum-v1",
            "Pendulum-v1",
            "continuous",
            -200.0,
            note="gymnasium sets no threshold for Pendulum; -200 is ours",
        ),
        Task("MountainCarContinuous-v0", "MountainCarContinuous-v0", "continuous", 90.0),
        Task(
            "LunarLanderContinuous-v3",
            "LunarLander-v3",
            "continuous",
            200.0,
            gym_kwargs=(("continuous", True),),
        ),
    ]
}


def get_task(name: str) -> Task:
    """The table entry for ``name``; an unknown name is an error that lists the known ones."""
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(
            f"task={name!r} is not a known task; allowed: {', '.join(sorted(TASKS))}"
        ) from None
