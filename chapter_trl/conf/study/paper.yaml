# @package _global_
# The seed paper's question (which replay strategy learns fastest) with 10 seeds a cell where
# runs are cheap and 5 where not (MountainCar-v0-goal, LunarLander-v3-goal): every
# strategy gets the same budget per task, at or near rl-baselines3-zoo's step counts
# (shared/reference/anchors.csv), and runs it in full (stop_on_convergence=false) so that every
# run has a whole learning curve; convergence is still recorded when it happens.
#   python -m chapter_trl study study=paper          then   python -m chapter_trl.report results/paper
study:
  name: paper
  dir: results/paper
  seeds: 10
  run:                            # every run of the study
    stop_on_convergence: false
    logger: {progress: false}
    checkpoint: {every_frames: 10_000, keep_final: false}
  cells:                          # a cell: one task under one recipe; strategies default to all 8
    CartPole-v1:                  # no goal version: the 4 strategies without H
      recipe: dqn
      strategies: [baseline, c, p, cp]
      overrides: {total_frames: 50_000}
    Acrobot-v1:
      recipe: dqn
      strategies: [baseline, c, p, cp]
      overrides: {total_frames: 100_000}     # zoo hyperparameters: chapter_trl/tuned/dqn/Acrobot-v1.yaml
    BitFlip-20:                   # experiments/bitflip.py's settings, 2,500 frames a bit
      recipe: dqn
      overrides:
        total_frames: 50_000
        loss.gamma: 0.98
        replay.batch_size: 256
        optim.lr: 1.0e-3
        target.hard_every: 500
        exploration.eps_end: 0.02
        exploration.annealing_frames: 5_000
        eval.every_episodes: 50
    MountainCar-v0-goal:          # scored at the eval goal on MountainCar-v0's threshold (-110)
      recipe: dqn
      seeds: 5
      overrides: {total_frames: 120_000}
    # DDPG cells: float32 matmuls in torch's BLAS pinned (auto picks bfloat16 on CPUs with AMX
    # and OpenBLAS on AMD CPUs, which would make a cell's runs differ by the machine they ran on)
    Pendulum-v1-goal:             # scored at the eval goal: Pendulum's own reward
      recipe: ddpg
      # evals every 2 episodes: every 10 (2,000 steps) was the seeds' whole spread of steps
      overrides: {total_frames: 20_000, eval.every_frames: 400, loss.matmul_precision: float32}
    FetchReach-v4:                # the robotics extra; chapter_trl/tuned/ddpg/FetchReach-v4.yaml
      recipe: ddpg
      # evals every ~2 episodes: every 10 (500 steps) could not tell the H variants apart
      overrides: {total_frames: 10_000, eval.every_frames: 96, loss.matmul_precision: float32}
    LunarLander-v3-goal:          # the slowest cell: last in each seed's round
      recipe: dqn
      seeds: 5
      overrides: {total_frames: 100_000}
