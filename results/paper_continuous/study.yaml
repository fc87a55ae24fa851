name: paper_continuous
cells:
  LunarLanderContinuous-v3-goal:
    recipe: ddpg
    task: LunarLanderContinuous-v3-goal
    strategies:
    - baseline
    - c
    - p
    - h
    - cp
    - ch
    - ph
    - chp
    seeds: 3
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - loss.matmul_precision=float32
    - eval.every_frames=10000
    - total_frames=300000
  MountainCarContinuous-v0-goal:
    recipe: ddpg
    task: MountainCarContinuous-v0-goal
    strategies:
    - baseline
    - c
    - p
    - h
    - cp
    - ch
    - ph
    - chp
    seeds: 3
    overrides:
    - stop_on_convergence=false
    - logger.progress=false
    - checkpoint.every_frames=10000
    - checkpoint.keep_final=false
    - loss.matmul_precision=float32
    - eval.every_frames=10000
    - total_frames=300000
