name: paper
cells:
  CartPole-v1:
    recipe: dqn
    task: CartPole-v1
    strategies:
    - baseline
    - c
    - p
    - cp
    seeds: 10
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=50000
  Acrobot-v1:
    recipe: dqn
    task: Acrobot-v1
    strategies:
    - baseline
    - c
    - p
    - cp
    seeds: 10
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=100000
  BitFlip-20:
    recipe: dqn
    task: BitFlip-20
    strategies:
    - baseline
    - c
    - p
    - h
    - cp
    - ch
    - ph
    - chp
    seeds: 10
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=50000
    - loss.gamma=0.98
    - replay.batch_size=256
    - optim.lr=0.001
    - target.hard_every=500
    - exploration.eps_end=0.02
    - exploration.annealing_frames=5000
    - eval.every_episodes=50
  MountainCar-v0-goal:
    recipe: dqn
    task: MountainCar-v0-goal
    strategies:
    - baseline
    - c
    - p
    - h
    - cp
    - ch
    - ph
    - chp
    seeds: 5
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=120000
  Pendulum-v1-goal:
    recipe: ddpg
    task: Pendulum-v1-goal
    strategies:
    - baseline
    - c
    - p
    - h
    - cp
    - ch
    - ph
    - chp
    seeds: 10
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=20000
    - eval.every_frames=400
    - loss.matmul_precision=float32
  FetchReach-v4:
    recipe: ddpg
    task: FetchReach-v4
    strategies:
    - baseline
    - c
    - p
    - h
    - cp
    - ch
    - ph
    - chp
    seeds: 10
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=10000
    - eval.every_frames=96
    - loss.matmul_precision=float32
  LunarLander-v3-goal:
    recipe: dqn
    task: LunarLander-v3-goal
    strategies:
    - baseline
    - c
    - p
    - h
    - cp
    - ch
    - ph
    - chp
    seeds: 5
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - total_frames=100000
