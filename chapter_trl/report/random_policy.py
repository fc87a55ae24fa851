"""A cell's random-policy score measured over whole episodes, where its runs' warm-ups end none.

The normalised score's 0 is the mean return of the uniform random policy. The report takes it
from the training episodes that end within the runs' uniform-random warm-up, at no extra cost. A
warm-up shorter than one episode ends none (MountainCarContinuous-v0-goal: 112 frames against
999-step episodes), which would leave the cell unscored and out of every score-based effect.
This runs the same policy (uniform over the task's action space, as the warm-up's
``action_spec.rand``) on the same env for whole episodes and writes the returns beside the
study's runs (``random_policy.json``), where the report reads them for such cells only.

    python -m chapter_trl.report.random_policy results/paper_continuous
        [--cell NAME ...] [--episodes 100] [--seed 0]

Without ``--cell`` it measures the cells whose finished runs ended no warm-up episode.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from chapter_trl.envs import make_gym_env
from chapter_trl.envs.tasks import get_task
from chapter_trl.machine import cpu_info
from chapter_trl.report.io import RANDOM_POLICY_FILE, load_design, load_runs, read_random_policy
from chapter_trl.report.stats import random_score_source
from chapter_trl.runlog import atomic_write_text


def random_returns(task_name: str, episodes: int, seed: int = 0) -> tuple[list[float], list[int]]:
    """(returns, lengths) of ``episodes`` episodes of the uniform random policy on the task's
    env (its time limit included); episode ``i`` is reset with seed ``seed + i``."""
    env = make_gym_env(get_task(task_name))
    env.action_space.seed(seed)
    returns, lengths = [], []
    for i in range(episodes):
        env.reset(seed=seed + i)
        total, steps, done = 0.0, 0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total, steps, done = total + float(reward), steps + 1, terminated or truncated
        returns.append(total)
        lengths.append(steps)
    env.close()
    return returns, lengths


def unscored_cells(study_dir: Path) -> list[str]:
    """The cells with finished runs but no random-policy score short of a measurement
    (``random_score_source``): no episode ended in their warm-ups, and they are not success-rate
    cells."""
    design = load_design(Path(study_dir))
    runs, _ = load_runs(Path(study_dir), design)
    by_cell = {c: [r for (cell, _, _), r in runs.items() if cell == c] for c in design.cells}
    return [c for c, rs in by_cell.items() if rs and random_score_source(rs) is None]


def measure(study_dir: Path, cells: list[str], episodes: int, seed: int) -> dict[str, dict]:
    """Measure ``cells`` (of the study's design) and merge them into its ``random_policy.json``."""
    study_dir = Path(study_dir)
    design = load_design(study_dir)
    for cell in cells:
        if cell not in design.cells:
            raise ValueError(
                f"--cell {cell!r} is not a cell of {study_dir}; allowed: {', '.join(design.cells)}"
            )
    out = read_random_policy(study_dir)
    for cell in cells:
        task = design.cells[cell]["task"]
        returns, lengths = random_returns(task, episodes, seed)
        out[cell] = {
            "task": task,
            "policy": "uniform over the action space",
            "episodes": episodes,
            "seed": seed,
            "mean_return": float(np.mean(returns)),
            "std_return": float(np.std(returns)),
            "mean_length": float(np.mean(lengths)),
            "returns": [round(r, 4) for r in returns],
            "cpu": cpu_info()["model"],
            "command": f"python -m chapter_trl.report.random_policy {study_dir} --cell {cell} "
            f"--episodes {episodes} --seed {seed}",
        }
    atomic_write_text(
        study_dir / RANDOM_POLICY_FILE, json.dumps(out, indent=1, sort_keys=True) + "\n"
    )
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("study_dir", type=Path)
    parser.add_argument("--cell", action="append", default=None)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}: must be >= 1")
    cells = args.cell or unscored_cells(args.study_dir)
    if not cells:
        parser.error(f"{args.study_dir}: every cell with runs has warm-up episodes; name --cell")
    out = measure(args.study_dir, cells, args.episodes, args.seed)
    print(json.dumps({c: {k: out[c][k] for k in ("episodes", "mean_return")} for c in cells}))


if __name__ == "__main__":
    main()
