"""The HER paper's Figure 1 on chapter_trl: success rate of DQN and DQN+HER on BitFlip-n.

Each (n, strategy, seed) is one `python -m chapter_trl dqn` run with a frame budget that grows
with n: ``--frames-per-bit`` x n up to n = 40, and beyond that x ``--growth`` for every 10 more bits
(the frames HER needs grow about 3x per 10 bits here: ~23k at n = 30, ~70k at 40, 170-230k at
50), so n = 50 gets 375k and n = 64 2.2M (at x2, 250k left one n = 50 seed of two at 0.55 and
rising). A run stops early once success >= 0.9 is confirmed over 100 episodes. ``--report``
also draws the figure (success rate against n, per seed) to ``results/bitflip.png``;
``python -m chapter_trl.report <study> --bitflip <jsonl>`` puts it in a study's report.
Results append to a JSON-lines file, one line per run, and runs already there are skipped, so
the same command resumes an interrupted sweep or extends it with more n or seeds.

    python experiments/bitflip.py                                # n = 10..50 and 64, 3 seeds
    python experiments/bitflip.py --ns 10 20 --seeds 0 1 2       # a part of it
    python experiments/bitflip.py --ns 40 50 --methods DQN+HER   # HER first: plain DQN is slow

The last line of output is one JSON object with the table's figures.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import torch

from chapter_trl.algos.dqn import make_agent
from chapter_trl.config import load_config
from chapter_trl.loop import train
from chapter_trl.plotting import bitflip_figure
from chapter_trl.runlog import atomic_write_text
from results import RESUMABLE, Results, exit_if_stopped

# Figure 1's design (the defaults): written beside the results (``bitflip.design.json``) so the
# report can say what of it has not run. The budget grows with n: frames_per_bit x n up to
# n = 40, x growth per 10 bits beyond (HER needs ~3x the frames per 10 more bits here).
BITFLIP_NS = (10, 20, 30, 40, 50, 64)
BITFLIP_SEEDS = (0, 1, 2)
STRATEGIES = {"DQN": "baseline", "DQN+HER": "h"}
BITFLIP_FRAMES_PER_BIT, BITFLIP_GROWTH = 2500, 3.0


def bitflip_budget(
    n: int, frames_per_bit: int = BITFLIP_FRAMES_PER_BIT, growth: float = BITFLIP_GROWTH
) -> int:
    """Frames for BitFlip-n: ``frames_per_bit * n``, times ``growth`` per 10 bits past 40."""
    return int(round(frames_per_bit * n * growth ** max(0.0, (n - 40) / 10), -3))


def design_budgets(ns, frames_per_bit: int, growth: float) -> dict[int, int]:
    """Each n of the sweep (the default design and whatever n this command adds to it) and its
    budget under this command's budget rule."""
    return {n: bitflip_budget(n, frames_per_bit, growth) for n in sorted({*BITFLIP_NS, *ns})}


def write_design(out: Path, ns, seeds, frames_per_bit: int, growth: float) -> Path:
    """``<out>.design.json``: the sweep (the default design and whatever n and seeds this command
    adds to it), each n's budget under this command's budget rule."""
    budgets = design_budgets(ns, frames_per_bit, growth)
    design = {
        "command": "python experiments/bitflip.py",
        "ns": list(budgets),
        "seeds": sorted({*BITFLIP_SEEDS, *seeds}),
        "methods": STRATEGIES,
        "frames_per_bit": frames_per_bit,
        "growth": growth,
        "budgets": {str(n): frames for n, frames in budgets.items()},
    }
    path = out.with_suffix(".design.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(design, indent=1) + "\n"
    if not path.exists() or path.read_text() != text:
        atomic_write_text(path, text)
    return path


def run(n: int, strategy: str, seed: int, frames: int, run_root: Path) -> dict:
    cfg = load_config(
        "dqn",
        [
            f"task=BitFlip-{n}",
            f"replay.strategy={strategy}",
            f"seed={seed}",
            f"total_frames={frames}",
            # the budget is in the name: a run is never resumed under another budget
            f"run_dir={run_root / f'bitflip{n}-{strategy}-s{seed}-f{frames}'}",
            "loss.gamma=0.98",
            "replay.batch_size=256",
            "replay.capacity=1000000",
            f"exploration.annealing_frames={max(1, frames // 10)}",
            "exploration.eps_end=0.02",
            "target.hard_every=500",
            "optim.lr=1e-3",
            "eval.every_episodes=50",
            "logger.wandb.mode=disabled",
            "logger.progress=false",
            *RESUMABLE,
        ],
    )
    s = train(cfg, make_agent)
    exit_if_stopped(s)
    success = s["confirm_mean"] if s["converged"] else (s["success_rate"] or 0.0)
    return {
        "n": n,
        "strategy": strategy,
        "seed": seed,
        "budget_frames": frames,
        "frames": s["frames"],
        "converged": s["converged"],
        "frames_to_0.9": s["steps_to_convergence"],
        "success": success,
        "wall_time_s": s["wall_time_s"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ns", type=int, nargs="+", default=list(BITFLIP_NS))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(BITFLIP_SEEDS))
    parser.add_argument("--methods", nargs="+", default=list(STRATEGIES), choices=list(STRATEGIES))
    parser.add_argument("--frames-per-bit", type=int, default=BITFLIP_FRAMES_PER_BIT)
    parser.add_argument(
        "--growth", type=float, default=BITFLIP_GROWTH, help="budget x this per 10 bits past 40"
    )
    parser.add_argument("--report", action="store_true", help="print the table; run nothing")
    parser.add_argument("--out", type=Path, default=Path("results/bitflip.jsonl"))
    parser.add_argument("--runs", type=Path, default=Path("runs/bitflip"))
    args = parser.parse_args()
    torch.set_num_threads(1)

    results = Results(args.out, key=("n", "strategy", "seed", "budget_frames"))
    write_design(args.out, args.ns, args.seeds, args.frames_per_bit, args.growth)
    for n in args.ns:
        for name in args.methods:
            strategy = STRATEGIES[name]
            for seed in args.seeds:
                frames = bitflip_budget(n, args.frames_per_bit, args.growth)
                done = results.has(n=n, strategy=strategy, seed=seed, budget_frames=frames)
                if done or args.report:
                    continue
                result = run(n, strategy, seed, frames, args.runs)
                results.add(result)
                print(
                    f"BitFlip-{n} {name} seed {seed}: success {result['success']:.2f}, "
                    f"frames {result['frames']}/{frames}",
                    flush=True,
                )

    table = {}
    print(
        f"\nsuccess rate (mean over seeds, min-max), budget {args.frames_per_bit} frames per bit, "
        f"x{args.growth:g} per 10 bits past 40"
    )
    print(f"{'n':>4} {'frames':>8}" + "".join(f"{name:>26}" for name in STRATEGIES))
    budgets = {n: bitflip_budget(n, args.frames_per_bit, args.growth) for n in args.ns}
    for n, frames in budgets.items():
        row = {}
        for name, strategy in STRATEGIES.items():
            key = (n, strategy, frames)
            rs = [
                r["success"]
                for r in results.rows
                if (r["n"], r["strategy"], r["budget_frames"]) == key and r["seed"] in args.seeds
            ]
            if rs:
                row[name] = {
                    "mean": statistics.mean(rs),
                    "min": min(rs),
                    "max": max(rs),
                    "runs": len(rs),
                }
        table[n] = row
        cells = [
            f"{c['mean']:.2f} ({c['min']:.2f}-{c['max']:.2f}) x{c['runs']}"
            if (c := row.get(name))
            else "-"
            for name in STRATEGIES
        ]
        print(f"{n:>4} {frames:>8}" + "".join(f"{c:>26}" for c in cells))
    # the figure is Figure 1 over the whole sweep, not only this command's n: a run of one n
    # must not redraw the committed figure with that n alone
    sweep = design_budgets(args.ns, args.frames_per_bit, args.growth)
    figure = bitflip_figure(
        [r for r in results.rows if sweep.get(r["n"]) == r["budget_frames"]],
        args.out.with_suffix(".png"),
    )
    print(f"figure: {figure}")
    print(
        json.dumps({"frames_per_bit": args.frames_per_bit, "growth": args.growth, "success": table})
    )


if __name__ == "__main__":
    main()
