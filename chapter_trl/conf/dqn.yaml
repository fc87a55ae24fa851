# DQN on the discrete tasks. Defaults are tuned on CartPole-v1 (cf. rl-baselines3-zoo).
defaults:
  - dqn_schema       # every key's type, from its default here (chapter_trl/schema.py)
  - common
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

network:
  hidden: [256, 256]

optim:
  lr: 2.3e-3
  max_grad_norm: 10
  utd: 0.5              # gradient updates per collected frame

loss:
  gamma: 0.99
  double_dqn: false
  loss_function: smooth_l1
  # float32: with bfloat16 hidden-layer matmuls the CartPole learning test (seed 1, 60k frames)
  # did not converge, and at DQN's batch 64 a 256x256 matmul gains less (~72 against ~106 us)
  matmul_precision: float32

target:
  type: hard            # hard or soft
  hard_every: 100       # updates between hard copies
  tau: 0.005            # soft

exploration:
  eps_init: 1.0
  eps_end: 0.04
  annealing_frames: 16_000
