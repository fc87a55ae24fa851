"""Why DDPG's `p` (and `h`) runs of MountainCarContinuous-v0-goal return -99.9 at every eval:
the actor's state after the first ``frames`` env steps of a study run, per strategy.

-99.9 is 999 steps at |a| = 1 (the action cost 0.1 a^2) without reaching the flag: full throttle
one way. This replays the opening of `study=paper_continuous`'s runs of the cell (each run's own
config.yaml, the PER beta schedule of the full 300k budget kept, so the first ``frames`` steps
are the study run's own; ``eval_matches_study`` checks that against the committed eval curve),
keeps the final checkpoint, and measures on every state in the buffer:

- the actor's pre-tanh output (``pre_tanh_abs_median``) and the share of actions with
  |a| > 0.99; tanh's derivative 1 - tanh^2 there (``tanh_grad_median``): the factor through
  which every actor update reaches the MLP. Past |pre-tanh| ~9.05 it is exactly 0 in float32
  (tanh rounds to 1): an actor that far out cannot come back whatever the critic says;
- the critic's dQ/da at the actor's action and the share of states where it points back from
  the bound the actor sits on (``critic_pulls_back``): the critic may already disagree;
- the flag transitions (terminations, +100) in the buffer and, under PER, their share of the
  sampling mass against their share of the buffer.

What it gave (10,000 frames, seed 0, Intel Xeon; each eval equal to the study run's): `baseline`
pre-tanh median |0.014|, no action saturated; `p` 14.4 and `h` 13.2, every action +1 (full
throttle right) and tanh's derivative 0 on every state, while the critic's dQ/da points back on
60% (`p`) and 46% (`h`) of them. Under `p` the buffer's 2 flag transitions hold 0.24% of the
sampling mass, 12x their share. Seed 1 at 20,000 frames (``20000 baseline p --seed 1``, whose
`p` run still returned -0.07 at 10k): `baseline` 0.076 (2.7% of actions saturated), `p` 14.1,
every action +1, derivative 0, the critic pointing back on 49%; its one flag transition holds
23x its share of the mass. Seed 2 (``20000 baseline p --seed 2``, AMD EPYC), whose `p` run is the
one of three that learned (converged at 40k): `p` 0.157, 0.6% of actions saturated, derivative
0.98, so the actor could still follow the critic (pointing back on 60%); `baseline` 1.24.
The combinations' seed 0 (``10000 cp ch ph chp``, Intel Xeon; its line is
`results/actor_saturation.jsonl`), each -99.9 at every eval of the study: pre-tanh
13.9 (`cp`), 13.6 (`ch`), 10.4 (`ph`), 12.1 (`chp`), every action +1, tanh's derivative 0 on
every state; the critic pointing back on 75%, 5%, 63% and 20% of them.

    python experiments/actor_saturation.py [frames] [strategy ...] [--seed N]
        (default 20000 baseline p h, seed 0: ~3 min a strategy on one core; one JSON line)
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import tempfile
from pathlib import Path

import torch

from chapter_trl.algos.ddpg import make_agent
from chapter_trl.loop import expected_updates, setup, train
from chapter_trl.machine import cpu_info
from chapter_trl.schema import saved_config

STUDY_RUNS = Path("results/paper_continuous/runs")
CELL = "MountainCarContinuous-v0-goal"


def study_run(strategy: str, seed: int) -> Path:
    """The committed study run of the cell for this strategy and seed (its config and curve)."""
    found = sorted(glob.glob(str(STUDY_RUNS / f"{CELL}-{strategy}-s{seed}-*" / "config.yaml")))
    if not found:
        raise SystemExit(
            f"no run of {CELL} {strategy} seed {seed} under {STUDY_RUNS}: run "
            f"`python -m chapter_trl study study=paper_continuous` first"
        )
    return Path(found[0]).parent


def opening_config(run: Path, frames: int, run_dir: Path):
    """The study run's config, cut to its first ``frames`` env steps with the same beta schedule
    (the one thing derived from total_frames), its checkpoint kept, logged to CSV only."""
    cfg = saved_config(run / "config.yaml", "ddpg")
    if cfg.replay.beta_steps is None:
        cfg.replay.beta_steps = expected_updates(cfg)
    cfg.total_frames = frames
    cfg.run_dir, cfg.resume = str(run_dir), None
    cfg.checkpoint.keep_final = True
    cfg.checkpoint.every_frames = frames
    cfg.logger.wandb.mode = "disabled"
    return cfg


def eval_curve(run: Path) -> dict[int, float]:
    """Env steps -> eval mean return, from a run folder's CSV logs (none before its first)."""
    if not (run / "logs" / "scalars" / "eval" / "frames.csv").exists():
        return {}

    def column(name: str) -> list[float]:
        with open(run / "logs" / "scalars" / "eval" / f"{name}.csv") as f:
            return [float(row[1]) for row in csv.reader(f)]

    return dict(zip(map(int, column("frames")), column("mean_return"), strict=True))


def restore(cfg):
    """The run of ``cfg`` as its last checkpoint left it (``loop.setup`` resuming it)."""
    cfg = cfg.copy()
    cfg.resume = cfg.run_dir
    return setup(cfg, make_agent)


def probe(run) -> dict:
    """A restored run's actor and critic on every state in its buffer."""
    storage, n = run.rb.storage, len(run.rb)
    td = storage[:n].clone()
    actor, critic = run.agent.loss.actor_network, run.agent.loss.value_network
    with torch.no_grad():
        actor(td)
    pre, action = td["action_param"][:, 0], td["action"].detach().requires_grad_(True)
    td.set("action", action)
    q = critic(td)["state_action_value"]
    (dq_da,) = torch.autograd.grad(q.sum(), action)
    dq_da = dq_da[:, 0]
    flags = td["next", "terminated"][:, 0]
    out = {
        "buffer": n,
        "pre_tanh_abs_median": round(pre.abs().median().item(), 3),
        "pre_tanh_positive": round((pre > 0).float().mean().item(), 4),
        "saturated": round((action.detach().abs() > 0.99).float().mean().item(), 4),
        "tanh_grad_median": float(f"{(1 - pre.tanh() ** 2).median().item():.3g}"),
        "dq_da_median": float(f"{dq_da.median().item():.3g}"),
        "critic_pulls_back": round((dq_da * pre.sign() < 0).float().mean().item(), 4),
        "flag_transitions": int(flags.sum()),
    }
    tree = getattr(run.rb.sampler, "_sum_tree", None)
    if tree is not None:  # PER: the flags' share of the sampling mass against the buffer's
        mass = torch.tensor([tree[i] for i in range(n)], dtype=torch.float64)
        out["flag_priority_share"] = float(f"{(mass[flags].sum() / mass.sum()).item():.3g}")
        out["flag_buffer_share"] = float(f"{flags.double().mean().item():.3g}")
    return out


def close(run) -> None:
    run.collector.shutdown()
    run.evaluator.close()
    run.log.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("frames", nargs="?", type=int, default=20_000)
    parser.add_argument("strategies", nargs="*", default=["baseline", "p", "h"])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    figures = {}
    with tempfile.TemporaryDirectory() as tmp:
        for strategy in args.strategies:
            study = study_run(strategy, args.seed)
            cfg = opening_config(study, args.frames, Path(tmp) / strategy)
            train(cfg, make_agent)
            mine, theirs = eval_curve(Path(cfg.run_dir)), eval_curve(study)
            run = restore(cfg)
            figures[strategy] = {
                "study_run": study.name,
                "evals": {str(k): round(v, 2) for k, v in mine.items()},
                "eval_matches_study": bool(mine)
                and all(theirs.get(k) == v for k, v in mine.items()),
                **probe(run),
            }
            close(run)
    print(
        json.dumps(
            {
                "benchmark": "actor_saturation",
                "task": CELL,
                "frames": args.frames,
                "seed": args.seed,
                "cpu": cpu_info(),
                "strategies": figures,
            }
        )
    )


if __name__ == "__main__":
    main()
