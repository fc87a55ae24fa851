name: weight_norm
cells:
  CartPole-v1:
    recipe: dqn
    task: CartPole-v1
    strategies:
    - p
    seeds: 5
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - replay.weight_norm=buffer
    - total_frames=50000
  LunarLander-v3-goal:
    recipe: dqn
    task: LunarLander-v3-goal
    strategies:
    - p
    - ph
    seeds: 5
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - replay.weight_norm=buffer
    - total_frames=100000
