"""Study folders as the loop and the study write them, made by hand for the report's tests."""

from __future__ import annotations

import json
from pathlib import Path

from omegaconf import OmegaConf

BUDGET = 1000
WARMUP = 100


def write_run(
    root: Path,
    cell,
    strategy,
    seed,
    *,
    converged_at,
    eval_curve,
    threshold=1.0,
    episodes=40,
    random_returns=(0.0, 0.0),
    metric="return",
    stopped=False,
    tag="0",
):
    """A run folder as the loop writes it: config, summary, eval and train scalars."""
    folder = root / "runs" / f"{cell}-{strategy}-s{seed}-{tag * 12}"
    (folder / "logs" / "scalars" / "eval").mkdir(parents=True)
    (folder / "logs" / "scalars" / "train").mkdir(parents=True)
    OmegaConf.save(
        OmegaConf.create({"total_frames": BUDGET, "collector": {"init_random_frames": WARMUP}}),
        folder / "config.yaml",
    )
    summary = {
        "task": cell,
        "strategy": strategy,
        "seed": seed,
        "converged": converged_at is not None,
        "episodes_to_convergence": None if converged_at is None else converged_at // 10,
        "steps_to_convergence": converged_at,
        "metric": metric,
        "threshold": threshold,
        "stopped_early": stopped,
        "frames": BUDGET,
        "episodes": episodes,
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    metric_file = "success_rate" if metric == "success" else "mean_return"
    scalars = folder / "logs" / "scalars"
    eval_rows = [(i + 1, f, s) for i, (f, s) in enumerate(eval_curve)]
    (scalars / "eval" / "frames.csv").write_text("".join(f"{e},{f}\n" for e, f, _ in eval_rows))
    (scalars / "eval" / f"{metric_file}.csv").write_text(
        "".join(f"{e},{s}\n" for e, _, s in eval_rows)
    )
    # warm-up episodes of 50 frames (2 end within the 100 random frames), then a learnt one
    returns = [*random_returns, 99.0]
    (scalars / "train" / "episode_length.csv").write_text(
        "".join(f"{i + 1},50\n" for i in range(len(returns)))
    )
    (scalars / "train" / "episode_return.csv").write_text(
        "".join(f"{i + 1},{r}\n" for i, r in enumerate(returns))
    )
    return folder
