# DDPG / TD3 on the continuous tasks. Defaults follow rl-baselines3-zoo's Pendulum-v1 settings.
defaults:
  - ddpg_schema       # every key's type, from its default here (chapter_trl/schema.py)
  - common
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

task: Pendulum-v1
total_frames: 50_000
algo: ddpg              # ddpg or td3

collector:
  frames_per_batch: 16
  init_random_frames: 5008  # uniform random actions first

replay:
  capacity: 200_000
  batch_size: 256

network:
  hidden: [400, 300]
  normalize_inputs: false  # running mean/std of observation and goal (the HER paper's; Fetch needs it)

optim:
  lr_actor: 1.0e-3
  lr_critic: 1.0e-3
  max_grad_norm: null
  utd: 1.0

loss:
  gamma: 0.98
  loss_function: l2

target:
  type: soft
  tau: 0.005

td3:                    # used when algo=td3
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 2

exploration:
  noise: gaussian       # gaussian or ou (Ornstein-Uhlenbeck); off during evaluation
  sigma_init: 0.1       # noise std in action units (Pendulum actions are in [-2, 2])
  sigma_end: 0.1
  annealing_frames: 1
