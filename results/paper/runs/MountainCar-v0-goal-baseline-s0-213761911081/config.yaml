task: MountainCar-v0-goal
total_frames: 120000
seed: 0
device: cpu
num_threads: 1
run_dir: /work/main/benchmarks/results/paper/runs/MountainCar-v0-goal-baseline-s0-213761911081
resume: auto
stop_on_convergence: false
tuned: MountainCar-v0
collector:
  frames_per_batch: 16
  init_random_frames: 1024
  n_envs: 1
replay:
  strategy: baseline
  capacity: 10000
  batch_size: 128
  storage: tensor
  alpha: 0.6
  beta: 0.4
  beta_final: 1.0
  beta_steps: null
  eps: 1.0e-06
  prioritization: proportional
  n_latest: 1
  her_strategy: future
  her_k: 4
  her_mode: sample
  sampler: null
  transforms: []
eval:
  every_episodes: 10
  episodes: 20
  confirm_episodes: 100
logger:
  every_updates: 100
  progress: false
  wandb:
    mode: offline
    project: chapter_trl
    group: paper/MountainCar-v0-goal/baseline
    tags:
    - paper
    - MountainCar-v0-goal
    - baseline
checkpoint:
  every_frames: 10000
  keep_final: false
network:
  hidden:
  - 256
  - 256
optim:
  lr: 0.004
  max_grad_norm: 10.0
  utd: 0.5
loss:
  lean: true
  matmul_precision: float32
  gamma: 0.98
  double_dqn: false
  loss_function: smooth_l1
target:
  type: hard
  hard_every: 300
  tau: 0.005
exploration:
  eps_init: 1.0
  eps_end: 0.07
  annealing_frames: 24000
