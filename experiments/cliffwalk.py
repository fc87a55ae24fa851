"""The PER paper's Blind Cliffwalk (Schaul et al. 2015, section 3.1 and Figure 2, setup in its
appendix B.1), replayed through chapter_trl's samplers.

The task: n states in a row and two actions; in each state one action (chosen at random per
state, so nothing generalises) moves right, the other ends the episode with reward 0; the right
action in the last state ends it with reward 1. The replay memory holds the transitions of all
2^n action sequences, each run until its episode ends, in random order: 2^(n+1) - 2 transitions,
only one of them rewarded, at the frequency a uniform random policy meets them.

The learner is the paper's: tabular Q-learning, one transition per update,
Q(s, a) += eta * w * delta, eta = 1/4, gamma = 1 - 1/n, Q initialised from N(0, 0.1^2). It learns
until the mean squared error of Q against the true Q* over all 2n state-action pairs is below
``--tol`` (1e-3; the paper says "the global loss", without a number), and we count the updates.
Replay is through the samplers of ``make_replay_buffer``:

- ``uniform``: the baseline's sampler (draws are i.i.d., so they are taken 1,024 at a time);
- ``proportional`` and ``rank``: strategy ``p``'s samplers, one draw a update, the drawn
  transition's priority set to its |delta| (Algorithm 1); new transitions start at the maximal
  priority, so each is seen at least once; no importance weights (beta = 0), as in the paper's
  section 3 experiments. ``rank`` re-sorts its ranking every 10 updates (``sort_every=10``);
  ``rank_sort1000`` keeps the recipes' 1,000, which suits batches of 64-256 (1,000 updates
  re-rank 64k-256k priorities) but leaves the ranking stale for 1,000 single-transition updates:
  it shows what that staleness costs;
- ``oracle``: the paper's hindsight oracle, which picks among the 2n distinct transitions the one
  whose update lowers the global loss most (cheap here: the task is deterministic).

    python experiments/cliffwalk.py                       # n = 2..14, 10 seeds, all four
    python experiments/cliffwalk.py --ns 16 --seeds 0 1   # more, appended
    python experiments/cliffwalk.py --alpha 1 --methods uniform proportional rank  # greedier PER

``alpha`` is the prioritization exponent of both variants: by default the values the paper
tuned on Atari (0.6 proportional, 0.7 rank); ``--alpha`` sets one for both (its own results
file), to see how the prioritized cost depends on it.

Rows append to ``results/cliffwalk.jsonl`` (a row per n, method, seed; rows already
there are skipped, so the same command resumes); the figure, median updates against memory size
on log-log axes with min/max bands, goes to ``results/cliffwalk.png``. The last line
of output is one JSON object with the medians and each method's ratio to uniform.
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from chapter_trl.plotting import pyplot
from chapter_trl.replay import make_replay_buffer
from results import Results, save_figure, spread

RESULTS = Path(__file__).parents[1] / "results"
METHODS = ("uniform", "proportional", "rank", "rank_sort1000", "oracle")
ALPHA = {"proportional": 0.6, "rank": 0.7}  # the paper's Atari values for each variant
SORT_EVERY = {"rank": 10, "rank_sort1000": 1000}
ETA, INIT_STD = 0.25, 0.1


def cliffwalk_memory(n: int, rng: np.random.Generator):
    """(transitions, right action per state): every transition of all 2^n action sequences, in
    the random order of the sequences. Columns: state, action, reward, next state, terminal."""
    right = rng.integers(0, 2, size=n)
    rows = []
    for seq in rng.permutation(2**n):
        for s in range(n):  # the s-th action of the sequence is taken in state s
            a = (int(seq) >> s) & 1
            if a != right[s]:
                rows.append((s, a, 0.0, s, True))
                break
            if s == n - 1:
                rows.append((s, a, 1.0, s, True))
                break
            rows.append((s, a, 0.0, s + 1, False))
    return rows, right


class Tabular:
    """Q-learning on a table, tracking the squared error to Q* so the criterion is O(1)."""

    def __init__(self, n: int, right: np.ndarray, rng: np.random.Generator):
        self.gamma = 1 - 1 / n
        self.q = rng.normal(0, INIT_STD, size=(n, 2)).tolist()
        self.target = [[0.0, 0.0] for _ in range(n)]
        for s in range(n):
            self.target[s][right[s]] = self.gamma ** (n - 1 - s)
        self.sq = sum((q - t) ** 2 for qs, ts in zip(self.q, self.target) for q, t in zip(qs, ts))
        self.pairs = 2 * n

    def delta(self, s, a, r, s2, terminal) -> float:
        bootstrap = 0.0 if terminal else self.gamma * max(self.q[s2])
        return r + bootstrap - self.q[s][a]

    def update(self, s, a, delta: float) -> None:
        old, target = self.q[s][a], self.target[s][a]
        new = old + ETA * delta
        self.q[s][a] = new
        self.sq += (new - target) ** 2 - (old - target) ** 2

    def loss(self) -> float:
        return self.sq / self.pairs


def learn(
    method: str, n: int, seed: int, tol: float, max_updates: int, initial="max", alpha=None
) -> dict:
    rng = np.random.default_rng(seed)
    rows, right = cliffwalk_memory(n, rng)
    agent = Tabular(n, right, rng)
    torch.manual_seed(seed)
    np.random.seed(seed)  # TorchRL's PrioritizedSampler draws with numpy's global RNG
    start = time.perf_counter()
    prioritized = functools.partial(_prioritized, initial=initial, alpha=alpha)
    updates = {"uniform": _uniform, "oracle": _oracle}.get(method, prioritized)(
        method, rows, agent, tol, max_updates
    )
    return {
        "n": n,
        "method": method,
        "seed": seed,
        "memory": len(rows),
        "updates": updates,
        "solved": updates is not None,
        "tol": tol,
        "seconds": round(time.perf_counter() - start, 2),
    }


def _buffer(strategy: str, rows: list, **kw):
    rb = make_replay_buffer(strategy, len(rows), 1, **kw)
    rb.extend(TensorDict(i=torch.arange(len(rows)), batch_size=[len(rows)]))
    return rb


def _uniform(method, rows, agent, tol, max_updates) -> int | None:
    rb = _buffer("baseline", rows)
    done = 0
    while done < max_updates:
        index, _ = rb.sampler.sample(rb.storage, 1024)
        for i in index.tolist():
            s, a, r, s2, terminal = rows[i]
            agent.update(s, a, agent.delta(s, a, r, s2, terminal))
            done += 1
            if agent.loss() < tol:
                return done
    return None


def _prioritized(method, rows, agent, tol, max_updates, initial="max", alpha=None) -> int | None:
    """``initial``: "max", every stored transition at the maximal priority (Algorithm 1's rule for
    new transitions: each is replayed at least once); "td", at the |delta| of the initial Q (one
    pass over the memory, counted as no updates). ``alpha``: None, the variant's ``ALPHA``."""
    variant = "proportional" if method == "proportional" else "rank"
    alpha = ALPHA[variant] if alpha is None else alpha
    rb = _buffer("p", rows, alpha=alpha, beta=0.0, prioritization=variant)
    sampler, storage = rb.sampler, rb.storage
    if variant == "rank":
        sampler.sort_every = SORT_EVERY[method]
    if initial == "td":
        deltas = [abs(agent.delta(*row)) for row in rows]
        rb.update_priority(torch.arange(len(rows)), torch.tensor(deltas))
        if variant == "rank":
            sampler.sort()
    for done in range(1, max_updates + 1):
        index, _ = sampler.sample(storage, 1)
        s, a, r, s2, terminal = rows[int(index[0])]
        delta = agent.delta(s, a, r, s2, terminal)
        rb.update_priority(index, torch.tensor([abs(delta)]))
        agent.update(s, a, delta)
        if agent.loss() < tol:
            return done
    return None


def _oracle(method, rows, agent, tol, max_updates) -> int | None:
    distinct = sorted(set(rows))  # one transition per (state, action): the task is deterministic
    for done in range(1, max_updates + 1):
        best, best_gain = None, 0.0
        for s, a, r, s2, terminal in distinct:
            delta = agent.delta(s, a, r, s2, terminal)
            old, target = agent.q[s][a], agent.target[s][a]
            gain = (old + ETA * delta - target) ** 2 - (old - target) ** 2
            if best is None or gain < best_gain:
                best, best_gain = (s, a, delta), gain
        agent.update(*best)
        if agent.loss() < tol:
            return done
    return None


def figure(rows: list[dict], path: Path) -> Path:
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(6, 4.2))
    colours = {
        "uniform": "k",
        "proportional": "tab:blue",
        "rank": "tab:red",
        "rank_sort1000": "tab:orange",
        "oracle": "c",
    }
    for method in METHODS:
        by_n = _by_n(rows, method)
        if not by_n:
            continue
        memory = [by_n[n]["memory"] for n in sorted(by_n)]
        med = [by_n[n]["median"] for n in sorted(by_n)]
        lo = [by_n[n]["min"] for n in sorted(by_n)]
        hi = [by_n[n]["max"] for n in sorted(by_n)]
        ax.plot(memory, med, marker="o", ms=3, color=colours[method], label=method)
        ax.fill_between(memory, lo, hi, color=colours[method], alpha=0.15, lw=0)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("transitions in the replay memory (2^(n+1) - 2)")
    ax.set_ylabel(f"updates until MSE(Q, Q*) < {rows[0]['tol']:g}")
    seeds = len({r["seed"] for r in rows})
    ax.set_title(f"Blind Cliffwalk: median of {seeds} seeds, min-max band")
    return save_figure(fig, ax, path)


def _by_n(rows: list[dict], method: str) -> dict[int, dict]:
    """Per n: median, min and max updates over the seeds (a seed that hit the cap counts as its
    cap, so the median is a lower bound where any did)."""
    out = {}
    for n in sorted({r["n"] for r in rows if r["method"] == method}):
        these = [r for r in rows if r["method"] == method and r["n"] == n]
        values = [r["updates"] if r["solved"] else r["cap"] for r in these]
        out[n] = {
            "memory": these[0]["memory"],
            **spread(values),
            "unsolved": sum(not r["solved"] for r in these),
        }
    return out


def summary(rows: list[dict]) -> dict:
    table = {m: _by_n(rows, m) for m in METHODS}
    common = set.intersection(*(set(t) for t in table.values() if t)) if rows else set()
    largest = max(common) if common else None
    ratios = {}
    if largest is not None and largest in table["uniform"]:  # ratios need uniform's run
        base = table["uniform"][largest]["median"]
        ratios = {
            m: table[m][largest]["median"] / base
            for m in METHODS
            if m != "uniform" and largest in table[m]
        }
    return {
        "median_updates": {m: {n: v["median"] for n, v in t.items()} for m, t in table.items()},
        "largest_n": largest,
        "ratio_to_uniform_at_largest_n": ratios,
        "seeds_at_largest_n": {
            m: len([r for r in rows if r["method"] == m and r["n"] == largest]) for m in METHODS
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ns", type=int, nargs="+", default=[2, 4, 6, 8, 10, 12, 14])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--tol", type=float, default=1e-3)
    parser.add_argument("--cap", type=int, default=50_000_000, help="updates before giving up")
    parser.add_argument(
        "--initial",
        choices=["max", "td"],
        default="max",
        help="the stored transitions' first priority: the maximal one (Algorithm 1), or the "
        "|delta| of the initial Q (results in cliffwalk_td_init.jsonl)",
    )
    parser.add_argument(
        "--alpha",
        type=float,
        help="one alpha for both prioritized variants instead of the Atari values (0.6 "
        "proportional, 0.7 rank); results in cliffwalk_alpha<alpha>.jsonl",
    )
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if args.out is None:
        name = "cliffwalk" + ("" if args.initial == "max" else "_td_init")
        name += "" if args.alpha is None else f"_alpha{args.alpha:g}"
        args.out = RESULTS / f"{name}.jsonl"
    torch.set_num_threads(1)
    results = Results(args.out, key=("n", "method", "seed", "tol"))
    for n in args.ns:
        for method in args.methods:
            for seed in args.seeds:
                if results.has(n=n, method=method, seed=seed, tol=args.tol):
                    continue
                row = learn(method, n, seed, args.tol, args.cap, args.initial, args.alpha)
                row["cap"] = args.cap
                if args.initial != "max":
                    row["initial"] = args.initial
                if args.alpha is not None:
                    row["alpha"] = args.alpha
                results.add(row)
                print(json.dumps(row), flush=True)
    rows = [r for r in results.rows if r["tol"] == args.tol]
    figure(rows, args.out.with_suffix(".png"))
    print(json.dumps(summary(rows)))


if __name__ == "__main__":
    main()
