"""DDPG and TD3 on the continuous tasks, beside rl-baselines3-zoo's published figures.

Each (task, algo, strategy, seed) is one `python -m chapter_trl ddpg` run with the task's frame
budget (or `--frames`); it runs the whole budget (no early stop) so the final eval return is
comparable with the zoo's.
Results append to a JSON-lines file and finished runs are skipped: the same command resumes or
extends the sweep.

    python experiments/continuous.py                                   # every task, 3 seeds
    python experiments/continuous.py --tasks Pendulum-v1 --seeds 0 1 2
    python experiments/continuous.py --tasks LunarLanderContinuous-v3 --seeds 0 --frames 50000

The last line of output is one JSON object with the table's figures.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from pathlib import Path

import torch

from chapter_trl.algos.ddpg import make_agent
from chapter_trl.config import load_config
from chapter_trl.loop import train
from results import RESUMABLE, Results, exit_if_stopped

# task -> (frame budget, peer figure at those steps: rl-baselines3-zoo DDPG mean return; for
# FetchReach the success rate of SB3's TD3+HER in ../shared/reference/her_anchors.csv)
TASKS = {
    "Pendulum-v1": (20_000, -152.1),
    "MountainCarContinuous-v0": (300_000, 93.5),
    "LunarLanderContinuous-v3": (300_000, 230.2),
    "FetchReach-v4": (10_000, 1.0),
}
RUNS = [("ddpg", "baseline"), ("ddpg", "cp"), ("td3", "baseline"), ("td3", "cp")]
# FetchReach: HER is the technique that matters (its goal reward is sparse); its hyperparameters
# (the HER paper's input normalisation) come from chapter_trl/tuned/ddpg/FetchReach-v4.yaml;
# `pip install -e '.[robotics]'`
TASK_RUNS = {"FetchReach-v4": [("ddpg", "baseline"), ("ddpg", "h"), ("td3", "h")]}


def first_step_at(run_dir: Path, threshold: float, metric: str) -> int | None:
    """Env frames at the first 20-episode eval whose metric reached the threshold."""
    name = "success_rate" if metric == "success" else "mean_return"
    evals = run_dir / "logs" / "scalars" / "eval" / f"{name}.csv"
    episodes = run_dir / "logs" / "scalars" / "train" / "episode_length.csv"
    if not evals.exists():
        return None
    lengths = [float(r[1]) for r in csv.reader(episodes.open())]
    for ep, mean in csv.reader(evals.open()):
        if float(mean) >= threshold:
            return int(sum(lengths[: int(ep)]))
    return None


def run(task: str, algo: str, strategy: str, seed: int, frames: int, root: Path) -> dict:
    run_dir = root / f"{task}-{algo}-{strategy}-s{seed}-f{frames}"
    cfg = load_config(
        "ddpg",
        [
            f"task={task}",
            f"algo={algo}",
            f"replay.strategy={strategy}",
            f"seed={seed}",
            f"total_frames={frames}",
            f"run_dir={run_dir}",
            "stop_on_convergence=false",
            "logger.wandb.mode=disabled",
            "logger.progress=false",
            *RESUMABLE,
        ],
    )
    s = train(cfg, make_agent)
    exit_if_stopped(s)
    return {
        "task": task,
        "algo": algo,
        "strategy": strategy,
        "seed": seed,
        "budget_frames": frames,
        "frames": s["frames"],
        "final_eval_return": s["last_eval"].get("mean_return"),
        "final_success": s["last_eval"].get("success_rate"),
        "converged": s["converged"],
        "steps_to_convergence": s["steps_to_convergence"],
        "first_eval_at_threshold": first_step_at(run_dir, s["threshold"], s["metric"]),
        "wall_time_s": s["wall_time_s"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument(
        "--frames", type=int, default=None, help="one budget for every task (default: each task's)"
    )
    parser.add_argument("--report", action="store_true", help="print the table; run nothing")
    parser.add_argument("--out", type=Path, default=Path("results/continuous.jsonl"))
    parser.add_argument("--runs", type=Path, default=Path("runs/continuous"))
    args = parser.parse_args()
    torch.set_num_threads(1)

    def budget(task: str) -> int:
        return args.frames or TASKS[task][0]

    results = Results(args.out, key=("task", "algo", "strategy", "seed", "budget_frames"))
    for task in args.tasks:
        for algo, strategy in TASK_RUNS.get(task, RUNS):
            for seed in args.seeds:
                frames = budget(task)
                done = results.has(
                    task=task, algo=algo, strategy=strategy, seed=seed, budget_frames=frames
                )
                if done or args.report:
                    continue
                result = run(task, algo, strategy, seed, frames, args.runs)
                results.add(result)
                print(json.dumps(result), flush=True)

    table = {}
    print("\nfinal 20-episode eval return (FetchReach: success rate), mean (min..max) over seeds;")
    print("frames at the first eval >= threshold")
    for task in args.tasks:
        peer = TASKS[task][1]
        frames = budget(task)
        fetch = task.startswith("Fetch")
        name = "SB3 TD3+HER success" if fetch else "rl-baselines3-zoo DDPG"
        print(f"{task} ({frames} frames; {name}: {peer})")
        for algo, strategy in TASK_RUNS.get(task, RUNS):
            rs = [
                r
                for r in results.rows
                if (r["task"], r["algo"], r["strategy"], r["budget_frames"])
                == (task, algo, strategy, frames)
                and r["seed"] in args.seeds
            ]
            if not rs:
                continue
            final = [r.get("final_success") if fetch else r["final_eval_return"] for r in rs]
            hit = [r["first_eval_at_threshold"] for r in rs]
            table[f"{task}/{algo}/{strategy}"] = {"final": final, "first_at_threshold": hit}
            done = [v for v in final if v is not None]  # None: the budget ended before any eval
            summary = (
                f"{statistics.mean(done):8.2f} ({min(done):.2f}..{max(done):.2f})"
                if done
                else "no eval"
            )
            print(f"  {algo:>4} {strategy:<8} {summary}  first at threshold: {hit}")
    print(json.dumps({"runs": table, "peer": {t: TASKS[t][1] for t in args.tasks}}))


if __name__ == "__main__":
    main()
