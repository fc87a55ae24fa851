# @package _global_
# The CER paper's claim: a large buffer hurts DQN and combined replay repairs it. Capacity 1e3 to
# 1e6 for baseline and c on CartPole-v1 (200k frames, 5 seeds) and LunarLander-v3 (300k, 3
# seeds): budgets that fill every buffer below 1e6 (at study=paper's 50k and 100k, 1e5 and 1e6
# held the same data and gave byte-identical runs).
#   python -m chapter_trl study study=buffer_size
study:
  name: buffer_size
  dir: results/buffer_size
  seeds: 5
  run:
    stop_on_convergence: false
    logger: {progress: false}
    checkpoint: {every_frames: 10_000, keep_final: false}
  cells:
    CartPole-v1-cap1e3: {recipe: dqn, task: CartPole-v1, strategies: [baseline, c], overrides: {total_frames: 200_000, replay.capacity: 1_000}}
    CartPole-v1-cap1e4: {recipe: dqn, task: CartPole-v1, strategies: [baseline, c], overrides: {total_frames: 200_000, replay.capacity: 10_000}}
    CartPole-v1-cap1e5: {recipe: dqn, task: CartPole-v1, strategies: [baseline, c], overrides: {total_frames: 200_000, replay.capacity: 100_000}}
    CartPole-v1-cap1e6: {recipe: dqn, task: CartPole-v1, strategies: [baseline, c], overrides: {total_frames: 200_000, replay.capacity: 1_000_000}}
    LunarLander-v3-cap1e3: {recipe: dqn, task: LunarLander-v3, seeds: 3, strategies: [baseline, c], overrides: {total_frames: 300_000, replay.capacity: 1_000}}
    LunarLander-v3-cap1e4: {recipe: dqn, task: LunarLander-v3, seeds: 3, strategies: [baseline, c], overrides: {total_frames: 300_000, replay.capacity: 10_000}}
    LunarLander-v3-cap1e5: {recipe: dqn, task: LunarLander-v3, seeds: 3, strategies: [baseline, c], overrides: {total_frames: 300_000, replay.capacity: 100_000}}
    LunarLander-v3-cap1e6: {recipe: dqn, task: LunarLander-v3, seeds: 3, strategies: [baseline, c], overrides: {total_frames: 300_000, replay.capacity: 1_000_000}}
