name: minatar_stepsize
cells:
  Breakout-lr2pow-9:
    recipe: dqn
    task: MinAtar/Breakout
    strategies:
    - baseline
    seeds: 3
    overrides:
    - total_frames=1000000
    - logger.progress=false
    - checkpoint.every_frames=50000
    - checkpoint.keep_final=false
    - optim.lr=0.001953125
  Asterix-lr2pow-13:
    recipe: dqn
    task: MinAtar/Asterix
    strategies:
    - baseline
    seeds: 3
    overrides:
    - total_frames=1000000
    - logger.progress=false
    - checkpoint.every_frames=50000
    - checkpoint.keep_final=false
    - optim.lr=0.0001220703125
