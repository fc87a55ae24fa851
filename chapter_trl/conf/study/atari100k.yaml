# @package _global_
# One Atari data point: DQN on ALE/Breakout-v5 for 100k agent steps (400k frames: the Atari 100k
# budget of Kaiser et al. 2019), baseline and p, 3 seeds. The tuned file's Nature DQN
# (chapter_trl/tuned/dqn/ALE.yaml) with Dopamine's DQN schedule (its baselines/atari README:
# 80,000 frames = 20,000 agent steps before learning, epsilon to 0.01 over 1M frames = 250k agent
# steps, a target copy every 32,000 frames = 8,000 agent steps = 2,000 updates at one update per
# 4 steps), so the first 100k steps can be set beside Dopamine's published DQN curve (its first
# iteration's training return). A run takes about 15 min of one core:
#   python -m chapter_trl study study=atari100k start_before=<ISO time>
study:
  name: atari100k
  dir: results/atari100k
  seeds: 3
  run:
    total_frames: 100_000
    collector: {init_random_frames: 20_000}
    exploration: {annealing_frames: 250_000}
    target: {hard_every: 2_000}
    eval: {every_frames: 100_000, episodes: 10}
    logger: {progress: false}
    checkpoint: {every_frames: 25_000, keep_final: false}
  cells:
    Breakout: {recipe: dqn, task: ALE/Breakout-v5, strategies: [baseline, p]}
