"""The CER paper's buffer-size experiment (Zhang & Sutton 2017, "A Deeper Look at Experience
Replay", its tabular grid world), replayed through chapter_trl's samplers.

The paper's finding: with plain experience replay a larger buffer slows learning (the newest
transitions are replayed less and less often as the buffer grows), and combined experience
replay, which puts the newest transition in every batch, makes the cost nearly independent of
the buffer size.

The task (our reading; the paper's figure gives no grid): a ``--grid`` x ``--grid`` open grid, start
in one corner, goal in the opposite one, four moves (a move into the border stays put), reward -1
a step, the episode ends at the goal. The learner: tabular Q-learning from replay only (no online
update), Q initialised to 0 (optimistic for -1 rewards), epsilon-greedy with epsilon 0.1, step
size 0.1, gamma 1, a batch of ``--batch`` (10) replayed transitions per env step, learning from
the first step. Each run lasts ``--steps`` env steps (120k: more than every buffer below 1e6 holds,
so each of them wraps; a buffer that never wraps is the same experiment as a larger one). The
cost is the mean episode length over the run (steps per episode, lower is faster learning).

Replay uses TorchRL's ``RandomSampler`` (the baseline's, via ``UniformSampler``) and, for CER,
chapter_trl's ``CombinedSampler`` around it, reading a storage of indices only
(``IndexStorage``): a ``TensorDictReplayBuffer`` write per env step costs ~400 us here, which
would make the sweep's 12M env steps hours.

    python experiments/cer_gridworld.py                              # 1e2..1e6, 10 seeds
    python experiments/cer_gridworld.py --capacities 100 1000 --seeds 0 1

Rows append to ``results/cer_gridworld.jsonl`` (skipped when there, so the same command
resumes); the figure goes to ``results/cer_gridworld.png``. The last line of output is
one JSON object with each strategy's median cost per capacity.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from chapter_trl.plotting import pyplot
from chapter_trl.replay.samplers import CombinedSampler, UniformSampler
from results import Results, save_figure, spread

RESULTS = Path(__file__).parents[1] / "results"
CAPACITIES = (100, 1_000, 10_000, 100_000, 1_000_000)
STRATEGIES = ("baseline", "c")
MOVES = ((0, 1), (1, 0), (0, -1), (-1, 0))
EPSILON, STEP_SIZE = 0.1, 0.1


class IndexStorage:
    """What TorchRL's samplers read of a ``Storage``: its length and ``_rand_given_ndim`` (a
    uniform draw of stored indices, as ``TensorStorage`` does for one dimension). The
    transitions themselves live in the benchmark's arrays, at the index the sampler returns."""

    def __init__(self, capacity: int):
        self.capacity, self.filled, self.cursor = capacity, 0, 0

    def write(self) -> int:
        """The slot of the next transition (a ring buffer)."""
        slot = self.cursor
        self.cursor = (self.cursor + 1) % self.capacity
        self.filled = min(self.filled + 1, self.capacity)
        return slot

    def __len__(self) -> int:
        return self.filled

    def _rand_given_ndim(self, batch_size: int) -> torch.Tensor:
        return torch.randint(0, self.filled, (batch_size,))


def run(strategy: str, capacity: int, seed: int, grid: int, steps: int, batch: int) -> dict:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    storage = IndexStorage(capacity)
    sampler = UniformSampler() if strategy == "baseline" else CombinedSampler(UniformSampler(), 1)
    s_buf = np.zeros(capacity, dtype=np.int64)
    a_buf = np.zeros(capacity, dtype=np.int64)
    s2_buf = np.zeros(capacity, dtype=np.int64)
    end_buf = np.zeros(capacity, dtype=bool)
    q = [[0.0] * 4 for _ in range(grid * grid)]
    goal = grid * grid - 1
    state, episodes, start = 0, 0, time.perf_counter()
    explore = rng.random(steps) < EPSILON
    random_action = rng.integers(0, 4, size=steps)
    for t in range(steps):
        if explore[t]:
            action = int(random_action[t])
        else:  # greedy, ties broken by the first: Q starts at 0 everywhere
            qs = q[state]
            action = qs.index(max(qs))
        row, col = divmod(state, grid)
        dr, dc = MOVES[action]
        row, col = min(max(row + dr, 0), grid - 1), min(max(col + dc, 0), grid - 1)
        nxt = row * grid + col
        slot = storage.write()
        s_buf[slot], a_buf[slot], s2_buf[slot], end_buf[slot] = state, action, nxt, nxt == goal
        sampler.extend(torch.tensor([slot]))
        index, _ = sampler.sample(storage, batch)
        for i in index.tolist():
            s, a, s2 = int(s_buf[i]), int(a_buf[i]), int(s2_buf[i])
            target = -1.0 if end_buf[i] else -1.0 + max(q[s2])
            q[s][a] += STEP_SIZE * (target - q[s][a])
        if nxt == goal:
            episodes, state = episodes + 1, 0
        else:
            state = nxt
    return {
        "strategy": strategy,
        "capacity": capacity,
        "seed": seed,
        "grid": grid,
        "steps": steps,
        "batch": batch,
        "episodes": episodes,
        "steps_per_episode": steps / max(episodes, 1),
        "wrapped": steps > capacity,
        "seconds": round(time.perf_counter() - start, 1),
    }


def table(rows: list[dict]) -> dict[str, dict[int, dict]]:
    out = {}
    for strategy in STRATEGIES:
        per = {}
        for capacity in sorted({r["capacity"] for r in rows}):
            values = [
                r["steps_per_episode"]
                for r in rows
                if r["strategy"] == strategy and r["capacity"] == capacity
            ]
            if values:
                per[capacity] = spread(values)
        out[strategy] = per
    return out


def figure(rows: list[dict], path: Path) -> Path:
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for strategy, colour in zip(STRATEGIES, ("k", "tab:green")):
        per = table(rows)[strategy]
        caps = sorted(per)
        ax.plot(caps, [per[c]["median"] for c in caps], marker="o", color=colour, label=strategy)
        ax.fill_between(
            caps,
            [per[c]["min"] for c in caps],
            [per[c]["max"] for c in caps],
            color=colour,
            alpha=0.15,
            lw=0,
        )
    ax.set_xscale("log")
    ax.set_xlabel("replay buffer capacity")
    ax.set_ylabel(f"mean steps per episode over {rows[0]['steps']:,} steps")
    seeds = len({r["seed"] for r in rows})
    ax.set_title(f"CER grid world {rows[0]['grid']}x{rows[0]['grid']}: median of {seeds} seeds")
    return save_figure(fig, ax, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--capacities", type=int, nargs="+", default=list(CAPACITIES))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    parser.add_argument("--strategies", nargs="+", default=list(STRATEGIES), choices=STRATEGIES)
    parser.add_argument("--grid", type=int, default=20)
    parser.add_argument("--steps", type=int, default=120_000)
    parser.add_argument("--batch", type=int, default=10)
    parser.add_argument("--out", type=Path, default=RESULTS / "cer_gridworld.jsonl")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = Results(args.out, key=("strategy", "capacity", "seed", "grid", "steps", "batch"))
    for seed in args.seeds:
        for capacity in args.capacities:
            for strategy in args.strategies:
                spec = {"grid": args.grid, "steps": args.steps, "batch": args.batch}
                if results.has(strategy=strategy, capacity=capacity, seed=seed, **spec):
                    continue
                row = run(strategy, capacity, seed, args.grid, args.steps, args.batch)
                results.add(row)
                print(json.dumps(row), flush=True)
    rows = [
        r
        for r in results.rows
        if (r["grid"], r["steps"], r["batch"]) == (args.grid, args.steps, args.batch)
    ]
    figure(rows, args.out.with_suffix(".png"))
    medians = {s: {c: v["median"] for c, v in t.items()} for s, t in table(rows).items()}
    print(json.dumps({"median_steps_per_episode": medians, **{"grid": args.grid}}))


if __name__ == "__main__":
    main()
