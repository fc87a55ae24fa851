name: buffer_size
cells:
  CartPole-v1-cap1e3:
    recipe: dqn
    task: CartPole-v1
    strategies:
    - baseline
    - c
    seeds: 5
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=200000
    - replay.capacity=1000
  CartPole-v1-cap1e4:
    recipe: dqn
    task: CartPole-v1
    strategies:
    - baseline
    - c
    seeds: 5
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=200000
    - replay.capacity=10000
  CartPole-v1-cap1e5:
    recipe: dqn
    task: CartPole-v1
    strategies:
    - baseline
    - c
    seeds: 5
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=200000
    - replay.capacity=100000
  CartPole-v1-cap1e6:
    recipe: dqn
    task: CartPole-v1
    strategies:
    - baseline
    - c
    seeds: 5
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=200000
    - replay.capacity=1000000
  LunarLander-v3-cap1e3:
    recipe: dqn
    task: LunarLander-v3
    strategies:
    - baseline
    - c
    seeds: 3
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=300000
    - replay.capacity=1000
  LunarLander-v3-cap1e4:
    recipe: dqn
    task: LunarLander-v3
    strategies:
    - baseline
    - c
    seeds: 3
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=300000
    - replay.capacity=10000
  LunarLander-v3-cap1e5:
    recipe: dqn
    task: LunarLander-v3
    strategies:
    - baseline
    - c
    seeds: 3
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=300000
    - replay.capacity=100000
  LunarLander-v3-cap1e6:
    recipe: dqn
    task: LunarLander-v3
    strategies:
    - baseline
    - c
    seeds: 3
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=300000
    - replay.capacity=1000000
