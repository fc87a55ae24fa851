"""Hindsight experience replay (Andrychowicz et al., 2017) on TorchRL's TensorDictReplayBuffer.

Transitions carry ``desired_goal`` and ``achieved_goal`` (and both under ``"next"``). A relabelled
transition gets as its goal the *next* achieved goal (the one reached by the step) of a step t' of
the same episode, and its reward *and* termination are recomputed by the task's goal functions, so
reaching a relabelled goal in a task that ends on success ends it.

What differs from ``torchrl.data.HERReplayBuffer`` (torchrl 0.15): that buffer takes the goal from
the pre-step achieved goal (so "final" never includes the last step's outcome), recomputes reward
only (a reached relabelled goal still bootstraps), and rescans the storage's done flags after every
write (cost grows with capacity). Here episode bookkeeping is kept as transitions are written, so
sampling is O(batch) whatever the capacity.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import torch
from tensordict import TensorDictBase
from torchrl.data import TensorDictReplayBuffer

GOAL = "desired_goal"
ACHIEVED = "achieved_goal"
NEXT_GOAL = ("next", GOAL)
NEXT_ACHIEVED = ("next", ACHIEVED)


class GoalFunctions(Protocol):
    """Vectorized goal functions of a goal task; ``td`` holds the transitions being relabelled."""

    def compute_reward(self, achieved_goal, desired_goal, td: TensorDictBase) -> torch.Tensor:
        """Reward for reaching ``achieved_goal`` (post-step) when aiming at ``desired_goal``."""

    def compute_terminated(self, achieved_goal, desired_goal, td: TensorDictBase) -> torch.Tensor:
        """Whether the step ends the episode under ``desired_goal``: bool [B, 1]."""


def relabel(td: TensorDictBase, goals: torch.Tensor, goal_task: GoalFunctions) -> None:
    """Give every transition of ``td`` the goal ``goals``, recomputing reward and termination."""
    td.set(GOAL, goals.to(td.get(GOAL).dtype))
    td.set(NEXT_GOAL, goals.to(td.get(GOAL).dtype))
    achieved = td.get(NEXT_ACHIEVED)
    reward = td.get(("next", "reward"))
    terminated = td.get(("next", "terminated"))
    new_reward = goal_task.compute_reward(achieved, goals, td).reshape(reward.shape)
    new_terminated = goal_task.compute_terminated(achieved, goals, td).reshape(terminated.shape)
    td.set(("next", "reward"), new_reward.to(reward.dtype))
    td.set(("next", "terminated"), new_terminated.to(torch.bool))
    truncated = td.get(("next", "truncated"), None)
    done = (
        new_terminated
        if truncated is None
        else new_terminated | truncated.reshape(terminated.shape)
    )
    td.set(("next", "done"), done)


def goal_steps(
    strategy: str, t: torch.Tensor, first: torch.Tensor, last: torch.Tensor
) -> torch.Tensor:
    """Episode steps whose next achieved goal becomes the new goal of step ``t``.

    ``first``/``last`` bound the usable steps of each transition's episode (inclusive). future:
    uniform on [t, last]; final: last; episode: uniform on [first, last].
    """
    if strategy == "final":
        return last.clone()
    low = t if strategy == "future" else first
    span = last - low + 1
    return low + (torch.rand(t.shape) * span).long().clamp_max(span - 1)


class HindsightReplayBuffer(TensorDictReplayBuffer):
    """HER at sample time (``her_mode="sample"``): a fraction k/(k+1) of each batch is relabelled.

    Bookkeeping: every transition gets a global write position p (slot = p mod capacity), and each
    slot remembers the positions of its episode's first and last transition (last = -1 while the
    episode runs). With ``n_envs`` envs, write time-major ([T, n_envs] flattened), so env e's
    transitions sit at positions e, e + n_envs, ...: an episode is an arithmetic run of positions
    and any of its steps is found in O(1). Only transitions of finished episodes are relabelled,
    which keeps "final" exact. Goals never cross the write position: "future" and "final" only look
    forward from a stored transition, and "episode" starts at the oldest position still stored.
    "random" draws from any stored transition, as in the HER paper's variant of that name.

    Priority updates through ``"index"`` reach the stored transition, relabelled or not.
    """

    def __init__(
        self,
        *,
        goal_task: GoalFunctions,
        strategy: str = "future",
        k: float = 4,
        n_envs: int = 1,
        **kwargs: Any,
    ):
        super().__init__(**kwargs)
        self.goal_task = goal_task
        self.strategy = strategy
        self.k = k
        self.relabel_fraction = k / (k + 1)
        self.n_envs = n_envs
        self._capacity = self._storage.max_size
        self._n_written = 0
        self._ep_first = torch.full((self._capacity,), -1, dtype=torch.long)
        self._ep_last = torch.full((self._capacity,), -1, dtype=torch.long)
        self._running_first = torch.full((n_envs,), -1, dtype=torch.long)  # per env, -1: none

    # --- writing -------------------------------------------------------------------------------
    def extend(self, tensordicts: TensorDictBase, *, update_priority: bool | None = None):
        tensordicts = tensordicts.reshape(-1)
        n = tensordicts.numel()
        if n % self.n_envs:
            raise ValueError(
                f"HER writes time-major batches of n_envs={self.n_envs} envs; got {n} transitions"
            )
        index = super().extend(tensordicts, update_priority=update_priority)
        self._record(tensordicts.get(("next", "done")).reshape(-1))
        return index

    def add(self, data: TensorDictBase) -> int:
        return self.extend(data.unsqueeze(0))[0]

    def _record(self, done: torch.Tensor) -> None:
        """Episode bounds for the ``done.numel()`` transitions just written, O(batch)."""
        s, cap = self.n_envs, self._capacity
        pos = (self._n_written + torch.arange(done.numel())).view(-1, s)  # [T, n_envs]
        done = done.view(-1, s)
        # first: a new episode starts at row 0 (if none runs) or right after a done
        starts = torch.zeros_like(done)
        starts[0] = self._running_first < 0
        starts[1:] = done[:-1]
        first = torch.where(starts, pos, torch.full_like(pos, -1))
        first[0] = torch.where(starts[0], pos[0], self._running_first)
        first = first.cummax(0).values
        # last: the next done at or after each row, -1 while the episode runs
        big = torch.iinfo(torch.long).max
        ends = torch.where(done, pos, torch.full_like(pos, big)).flip(0).cummin(0).values.flip(0)
        last = torch.where(ends == big, torch.full_like(ends, -1), ends)
        # episodes that started in earlier writes and end here: write their end back
        oldest = max(0, self._n_written + done.numel() - cap)
        for e in range(s):
            if self._running_first[e] >= 0 and done[:, e].any():
                run = torch.arange(max(self._running_first[e].item(), oldest), pos[0, e], s)
                run = run[(run - pos[0, e]) % s == 0]
                self._ep_last[run % cap] = last[0, e]
        slots = pos.reshape(-1) % cap
        self._ep_first[slots] = first.reshape(-1)
        self._ep_last[slots] = last.reshape(-1)
        self._running_first = torch.where(done[-1], torch.full_like(first[-1], -1), first[-1])
        self._n_written += done.numel()

    # --- sampling ------------------------------------------------------------------------------
    def _sample(self, batch_size: int) -> tuple[Any, dict]:
        data, info = super()._sample(batch_size)
        slots = torch.as_tensor(info["index"]).reshape(-1)
        last = self._ep_last[slots]
        mask = (torch.rand(slots.shape) < self.relabel_fraction) & (last >= 0)
        with data.unlock_():
            data.set("her_relabelled", mask.clone())
        if not mask.any():
            return data, info
        slots, last = slots[mask], last[mask]
        pos = self._position(slots)
        if self.strategy == "random":
            goal_slots = torch.randint(len(self._storage), slots.shape)
        else:
            oldest = max(0, self._n_written - self._capacity)
            first = self._ep_first[slots]
            # first usable step: the oldest still stored, on the episode's stride
            first = torch.where(
                first < oldest,
                first + (oldest - first + self.n_envs - 1) // self.n_envs * self.n_envs,
                first,
            )
            step = lambda p: (p - first) // self.n_envs
            t_goal = goal_steps(self.strategy, step(pos), step(first), step(last))
            goal_slots = (first + t_goal * self.n_envs) % self._capacity
        goals = self._storage._storage.get(NEXT_ACHIEVED)[goal_slots]
        sub = data[mask]
        relabel(sub, goals, self.goal_task)
        with data.unlock_():
            data[mask] = sub
        return data, info

    def _position(self, slots: torch.Tensor) -> torch.Tensor:
        """Global write position of each slot (the newest write that landed in it)."""
        cap, n = self._capacity, self._n_written
        cursor = n % cap
        wraps = (n // cap) - (slots >= cursor).long()  # slots at/after the cursor are one lap older
        return wraps * cap + slots

    # --- checkpointing -------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        her = {k: _copy(v) for k, v in self.state_dict_her().items()}
        return {**super().state_dict(), "_her": her}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        state_dict = dict(state_dict)
        her = state_dict.pop("_her")
        super().load_state_dict(state_dict)
        self._load_her(her)

    def _load_her(self, her: dict[str, Any]) -> None:
        self._n_written = her["n_written"]
        self._ep_first = her["ep_first"].clone()
        self._ep_last = her["ep_last"].clone()
        self._running_first = her["running_first"].clone()

    def dumps(self, path) -> None:
        super().dumps(path)
        torch.save(self.state_dict_her(), Path(path) / "her.pt")

    def loads(self, path) -> None:
        super().loads(path)
        self._load_her(torch.load(Path(path) / "her.pt"))

    def state_dict_her(self) -> dict[str, Any]:
        return {
            "n_written": self._n_written,
            "ep_first": self._ep_first,
            "ep_last": self._ep_last,
            "running_first": self._running_first,
        }


class HindsightStoreReplayBuffer(TensorDictReplayBuffer):
    """HER at write time (``her_mode="store"``, the seed paper's variant): when an episode ends,
    ``k`` relabelled copies of each of its transitions are written beside the originals, each with
    its own priority. Episodes are gathered per env until they end (O(episode length) memory)."""

    def __init__(
        self,
        *,
        goal_task: GoalFunctions,
        strategy: str = "future",
        k: int = 4,
        n_envs: int = 1,
        **kwargs: Any,
    ):
        super().__init__(**kwargs)
        if int(k) != k:
            raise ValueError(f"replay.her_k={k!r} is not allowed; her_mode=store needs an integer")
        self.goal_task = goal_task
        self.strategy = strategy
        self.k = int(k)
        self.n_envs = n_envs
        self._running: list[list[TensorDictBase]] = [[] for _ in range(n_envs)]

    def extend(self, tensordicts: TensorDictBase, *, update_priority: bool | None = None):
        tensordicts = tensordicts.reshape(-1)
        copies = self._copies_of_finished_episodes(tensordicts)
        if copies is not None and self.k:
            super().extend(copies, update_priority=update_priority)
        # originals last, so the newest indices (CER) are real transitions
        return super().extend(tensordicts, update_priority=update_priority)

    def add(self, data: TensorDictBase) -> int:
        return self.extend(data.unsqueeze(0))[0]

    def _copies_of_finished_episodes(self, td: TensorDictBase) -> TensorDictBase | None:
        columns = td.view(-1, self.n_envs)
        done = columns.get(("next", "done")).reshape(columns.shape)
        copies = []
        for e in range(self.n_envs):
            begin = 0
            for t in torch.nonzero(done[:, e]).reshape(-1).tolist():
                episode = torch.cat(self._running[e] + [columns[begin : t + 1, e]])
                self._running[e] = []
                copies.append(self._relabelled(episode))
                begin = t + 1
            if begin < columns.shape[0]:
                self._running[e].append(columns[begin:, e].clone())
        return torch.cat(copies) if copies else None

    def _relabelled(self, episode: TensorDictBase) -> TensorDictBase:
        length = episode.numel()
        t = torch.arange(length).repeat_interleave(self.k)
        if self.strategy == "random" and len(self._storage):
            goals = self._storage._storage.get(NEXT_ACHIEVED)[
                torch.randint(len(self._storage), t.shape)
            ]
        else:
            strategy = "episode" if self.strategy == "random" else self.strategy
            steps = goal_steps(strategy, t, torch.zeros_like(t), torch.full_like(t, length - 1))
            goals = episode.get(NEXT_ACHIEVED)[steps]
        copies = episode[t].clone()
        relabel(copies, goals, self.goal_task)
        return copies

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "_her_running": [list(r) for r in self._running]}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        state_dict = dict(state_dict)
        self._running = [list(r) for r in state_dict.pop("_her_running")]
        super().load_state_dict(state_dict)

    def dumps(self, path) -> None:
        super().dumps(path)
        torch.save(self._running, Path(path) / "her_running.pt")

    def loads(self, path) -> None:
        super().loads(path)
        self._running = torch.load(Path(path) / "her_running.pt", weights_only=False)


def _copy(value):
    return value.clone() if isinstance(value, torch.Tensor) else value
