# @package _global_
# The MinAtar paper's learning curves at the step sizes they were drawn at. Its repository's
# learning-curve figure (img/learning_curves.gif) is not at examples/dqn.py's 2.5e-4 for every
# game: each DQN curve ends (5M frames) where the sensitivity figure (img/sensitivity_curves.gif,
# final 100 episodes against log2 of the step size, swept over powers of 2) puts that game's best
# step size (experiments/minatar_published.py --sensitivity reads it). Breakout's curve ends at
# ~10, the sweep's peak at 2^-9 (10.3; 2^-12 gives 8.9); Asterix's at ~17, the peak at 2^-13
# (16.7; 2^-12 gives 12.0). This study runs study=minatar's baseline at those two step sizes for
# the same 1M frames, so that the published curves can be set beside runs at their own settings
# (experiments/minatar_published.py --stepsize results/minatar_stepsize). SpaceInvaders' peak is
# 2^-12 and Freeway's flat (2^-11: 49.9, 2^-12: 49.3), where study=minatar's runs already are.
#   python -m chapter_trl study study=minatar_stepsize start_before=<ISO time>
study:
  name: minatar_stepsize
  dir: results/minatar_stepsize
  seeds: 3
  run:
    total_frames: 1_000_000
    logger: {progress: false}
    checkpoint: {every_frames: 50_000, keep_final: false}
  cells:
    Breakout-lr2pow-9:
      {recipe: dqn, task: MinAtar/Breakout, strategies: [baseline], overrides: {optim.lr: 0.001953125}}
    Asterix-lr2pow-13:
      {recipe: dqn, task: MinAtar/Asterix, strategies: [baseline], overrides: {optim.lr: 0.0001220703125}}
