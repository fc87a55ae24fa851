name: atari100k
cells:
  Breakout:
    recipe: dqn
    task: ALE/Breakout-v5
    strategies:
    - baseline
    - p
    seeds: 3
    overrides:
    - total_frames=100000
    - collector.init_random_frames=20000
    - exploration.annealing_frames=250000
    - target.hard_every=2000
    - eval.every_frames=100000
    - eval.episodes=10
    - logger.progress=false
    - checkpoint.every_frames=25000
    - checkpoint.keep_final=false
