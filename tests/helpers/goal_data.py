"""Synthetic goal-task data for the replay tests: goal functions and episode streams whose
achieved goals name their episode and step, so a relabelled goal can be checked exactly."""

from __future__ import annotations

import torch
from tensordict import TensorDict


class SparseReachGoal:
    """The robotics tasks' rule (Fetch, our goal tasks): reward 0 and termination when the
    achieved goal equals the goal, else reward -1."""

    def compute_reward(self, achieved_goal, desired_goal, td):
        return (achieved_goal == desired_goal).all(-1, keepdim=True).float() - 1.0

    def compute_terminated(self, achieved_goal, desired_goal, td):
        return (achieved_goal == desired_goal).all(-1, keepdim=True)


class UnitReachGoal:
    """TorchRL's HER tests' rule: reward 1 when the achieved goal equals the goal, else 0, and
    termination there."""

    def compute_reward(self, achieved_goal, desired_goal, td):
        return (achieved_goal == desired_goal).all(-1, keepdim=True).float()

    def compute_terminated(self, achieved_goal, desired_goal, td):
        return (achieved_goal == desired_goal).all(-1, keepdim=True)


def episode_stream(n_envs, lengths, seed=0):
    """Time-major transitions of ``n_envs`` envs, each running episodes of the given lengths."""
    g = torch.Generator().manual_seed(seed)
    per_env = []
    next_id = [0]
    for e in range(n_envs):
        rows = []
        for length in lengths[e]:
            ep = next_id[0]
            next_id[0] += 1
            for t in range(length):
                rows.append((ep, t, length))
        per_env.append(rows)
    T = min(len(r) for r in per_env)
    out = []
    for t in range(T):
        for e in range(n_envs):
            ep, step, length = per_env[e][t]
            out.append((ep, step, length, e))
    ep, step, length, env = (torch.tensor(c) for c in zip(*out))
    n = len(out)
    goal = torch.randint(1000, 2000, (n, 2), generator=g).float()  # never reached
    last = step == length - 1
    return TensorDict(
        {
            "observation": torch.stack([ep, step], -1).float(),
            "desired_goal": goal,
            "achieved_goal": torch.stack([ep, step], -1).float(),
            "action": torch.zeros(n, dtype=torch.long),
            "length": length,
            "env": env,
            "next": {
                "observation": torch.stack([ep, step + 1], -1).float(),
                "desired_goal": goal,
                "achieved_goal": torch.stack([ep, step + 1], -1).float(),
                "reward": -torch.ones(n, 1),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
                "truncated": last[:, None],
                "done": last[:, None],
            },
        },
        [n],
    )


def write(rb, stream, chunk):
    """``stream`` into ``rb`` in chunks of ``chunk`` transitions, as a collector writes."""
    for i in range(0, stream.numel(), chunk):
        rb.extend(stream[i : i + chunk])


def episodes(lengths: list[int], tag: str) -> TensorDict:
    """Episodes back to back; achieved goals carry the step's global position (``tag="step"``)
    or its episode's number (``tag="episode"``) in every coordinate; goals are never reached."""
    n = sum(lengths)
    ends = torch.tensor(lengths).cumsum(0) - 1
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[ends] = True
    episode = torch.repeat_interleave(torch.arange(len(lengths)), torch.tensor(lengths))
    ids = torch.arange(n) if tag == "step" else episode
    achieved = ids.float()[:, None].expand(n, 3).clone()
    goal = torch.full((n, 3), -5.0)
    return TensorDict(
        {
            "observation": torch.randn(n, 4),
            "desired_goal": goal,
            "achieved_goal": achieved,
            "action": torch.randn(n, 2),
            "episode": episode,
            "next": {
                "observation": torch.randn(n, 4),
                "desired_goal": goal.clone(),
                "achieved_goal": achieved.clone(),
                "reward": torch.full((n, 1), -99.0),
                "done": done,
                "terminated": done.clone(),
                "truncated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        [n],
    )
