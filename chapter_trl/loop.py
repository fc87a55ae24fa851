"""The off-policy training loop, shared by every algorithm and every replay strategy.

collect -> extend the buffer -> sample, update, send priorities -> evaluate -> log. The algorithm
is an ``Agent`` (chapter_trl.algos.base) and the replay strategy is the buffer it samples from;
neither appears as a branch here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from datetime import datetime
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig
from torchrl.collectors import Collector
from tqdm import tqdm

from chapter_trl.algos.base import Agent
from chapter_trl.config import to_yaml, validate
from chapter_trl.envs import make_env
from chapter_trl.evaluation import Convergence, Evaluator
from chapter_trl.replay import make_replay_buffer, parse_strategy
from chapter_trl.runlog import RunLogger, atomic_write_text
from chapter_trl.tasks import GOAL_TASK_EXAMPLES, get_task


def make_run_dir(cfg: DictConfig) -> Path:
    if cfg.run_dir:
        path = Path(cfg.run_dir)
    else:
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S-%f")
        path = Path("runs") / f"{cfg.task}-{cfg.replay.strategy}-s{cfg.seed}-{stamp}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def expected_updates(cfg: DictConfig) -> int:
    """Updates in a full run: the PER beta schedule reaches beta_final at the last one."""
    return max(1, math.ceil((cfg.total_frames - cfg.collector.init_random_frames) * cfg.optim.utd))


def build_replay_buffer(cfg: DictConfig, task):
    r = cfg.replay
    if "h" in parse_strategy(r.strategy) and not task.goal:
        raise ValueError(
            f"replay.strategy={r.strategy!r} uses HER, but task={task.name!r} has no goals; "
            f"HER needs a goal task ({', '.join(GOAL_TASK_EXAMPLES)})"
        )
    return make_replay_buffer(
        r.strategy,
        r.capacity,
        r.batch_size,
        alpha=r.alpha,
        beta=r.beta,
        beta_final=r.beta_final,
        beta_steps=r.beta_steps or expected_updates(cfg),
        eps=r.eps,
        n_latest=r.n_latest,
        her_strategy=r.her_strategy,
        her_k=r.her_k,
        her_mode=r.her_mode,
        goal_task=task.goal_functions,
        storage=r.storage,
        device=cfg.device,
    )


def evaluate(evaluator, convergence, log, cfg, episodes: int, frames: int):
    """One eval (and, when its score reaches the threshold, the confirmation run); returns the
    score convergence is judged on and the logged metrics."""
    metric = evaluator.task.metric
    result = evaluator.run(cfg.eval.episodes)
    log.log(result.metrics(), episodes)

    def confirm() -> float:
        confirmation = evaluator.run(cfg.eval.confirm_episodes)
        log.log(confirmation.metrics("eval/confirm_"), episodes)
        return confirmation.score(metric)

    convergence.observe(result.score(metric), episodes, frames, confirm)
    return result.score(metric), result.metrics()


def train(cfg: DictConfig, make_agent: Callable[[DictConfig, object], Agent], action: str) -> dict:
    """Train until ``total_frames`` (or convergence, if ``stop_on_convergence``); returns the
    summary also written to ``<run_dir>/summary.json``."""
    # Everything that can reject the config runs before the first env step.
    validate(cfg, action)
    task = get_task(cfg.task)
    rb = build_replay_buffer(cfg, task)
    torch.set_num_threads(cfg.num_threads)
    torch.set_flush_denormal(True)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)

    env = make_env(task, cfg.seed, cfg.device)
    agent = make_agent(cfg, env)
    run_dir = make_run_dir(cfg)
    atomic_write_text(run_dir / "config.yaml", to_yaml(cfg))
    log = RunLogger(
        run_dir, cfg, wandb_mode=cfg.logger.wandb.mode, project=cfg.logger.wandb.project
    )
    evaluator = Evaluator(task, agent.greedy, seed=cfg.seed + 10_000)
    convergence = Convergence(task.threshold)
    collector = Collector(
        env,
        agent.policy,
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=cfg.total_frames,
        init_random_frames=cfg.collector.init_random_frames,
        device=cfg.device,
        auto_register_policy_transforms=False,
    )

    frames = episodes = 0
    update_credit = 0.0
    next_eval = cfg.eval.every_episodes
    last_eval = float("nan")
    last_metrics: dict[str, float] = {}
    start = time.perf_counter()
    pbar = tqdm(total=cfg.total_frames, unit="f", disable=not cfg.logger.progress)
    for data in collector:
        # 1. store what was collected
        data = data.reshape(-1)
        rb.extend(data)
        frames += data.numel()
        agent.explore_step(data.numel())
        done = data["next", "done"].reshape(-1)
        for ret, length in zip(
            data["next", "episode_reward"][done].reshape(-1).tolist(),
            data["next", "step_count"][done].reshape(-1).tolist(),
        ):
            episodes += 1
            log.log({"train/episode_return": ret, "train/episode_length": length}, episodes)

        # 2. learn: utd updates per frame collected after the random warm-up
        update_credit += (
            max(0, min(data.numel(), frames - cfg.collector.init_random_frames)) * cfg.optim.utd
        )
        while update_credit >= 1:
            update_credit -= 1
            batch = rb.sample()
            loss, td_abs = agent.update(batch)
            rb.update_priority(batch["index"], td_abs)
            if agent.n_updates % cfg.logger.every_updates == 0:
                fps = frames / (time.perf_counter() - start)
                log.log(
                    {"train/loss": loss, "train/buffer_size": len(rb), "train/fps": fps}
                    | {f"train/{k}": v for k, v in agent.metrics().items()},
                    frames,
                )

        # 3. evaluate every eval.every_episodes training episodes
        if episodes >= next_eval:
            next_eval = (episodes // cfg.eval.every_episodes + 1) * cfg.eval.every_episodes
            last_eval, last_metrics = evaluate(evaluator, convergence, log, cfg, episodes, frames)

        pbar.update(data.numel())
        pbar.set_postfix(
            fps=f"{frames / (time.perf_counter() - start):.0f}",
            eval=f"{last_eval:.1f}",
            refresh=False,
        )
        if convergence.converged and cfg.stop_on_convergence:
            break

    pbar.close()
    collector.shutdown()
    evaluator.close()
    summary = {
        "task": cfg.task,
        "strategy": cfg.replay.strategy,
        "seed": cfg.seed,
        "converged": convergence.converged,
        "episodes_to_convergence": convergence.episode,
        "steps_to_convergence": convergence.step,
        "confirm_mean": convergence.confirm_mean,
        "metric": task.metric,
        "threshold": task.threshold,
        "best_eval_mean": None
        if convergence.best_eval_mean == -math.inf
        else convergence.best_eval_mean,
        "last_eval": {k.removeprefix("eval/"): float(v) for k, v in last_metrics.items()},
        "success_rate": _float_or_none(last_metrics.get("eval/success_rate")),
        "frames": frames,
        "episodes": episodes,
        "updates": agent.n_updates,
        "wall_time_s": time.perf_counter() - start,
        "run_dir": str(run_dir),
    }
    log.write_summary(summary)
    log.plot(f"{cfg.task} {cfg.replay.strategy} seed {cfg.seed}", task.threshold)
    log.close()
    return summary


def _float_or_none(value) -> float | None:
    return None if value is None else float(value)
