# @package _global_
# The seed paper's own DDPG tasks, as goal tasks (scored at the eval goal on the original task's
# threshold), all 8 strategies x 3 seeds at rl-baselines3-zoo's 300k frames. ~15 h of one core:
# it runs in parts, the same command continuing it.
#   python -m chapter_trl study study=paper_continuous  then  python -m chapter_trl.report results/paper_continuous
study:
  name: paper_continuous
  dir: results/paper_continuous
  seeds: 3
  run:
    stop_on_convergence: false
    logger: {progress: false}
    checkpoint: {every_frames: 10_000, keep_final: false}
    loss: {matmul_precision: float32}   # the same arithmetic on every CPU
    eval: {every_frames: 10_000}        # episodes run to 1,000 steps: every 10 would be 10k+ apart
  cells:
    LunarLanderContinuous-v3-goal:
      recipe: ddpg
      overrides: {total_frames: 300_000}
    MountainCarContinuous-v0-goal:
      recipe: ddpg
      overrides: {total_frames: 300_000}
