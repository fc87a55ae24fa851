task: FetchReach-v4
total_frames: 10000
seed: 9
device: cpu
num_threads: 1
run_dir: benchmarks/results/paper/runs/FetchReach-v4-chp-s9-809128383293
resume: auto
stop_on_convergence: false
tuned: FetchReach-v4
collector:
  frames_per_batch: 16
  init_random_frames: 1008
  n_envs: 1
loss:
  lean: true
  matmul_precision: float32
  gamma: 0.98
  loss_function: l2
replay:
  strategy: chp
  capacity: 200000
  batch_size: 256
  storage: tensor
  alpha: 0.6
  beta: 0.4
  beta_final: 1.0
  beta_steps: null
  eps: 1.0e-06
  prioritization: proportional
  weight_norm: batch
  n_latest: 1
  her_strategy: future
  her_k: 4
  her_mode: sample
  sampler: null
  transforms: []
eval:
  every_episodes: 10
  every_frames: 96
  episodes: 20
  confirm_episodes: 100
logger:
  every_updates: 100
  progress: false
  wandb:
    mode: offline
    project: chapter_trl
    group: paper/FetchReach-v4/chp
    tags:
    - paper
    - FetchReach-v4
    - chp
checkpoint:
  every_frames: 10000
  keep_final: false
algo: ddpg
network:
  hidden:
  - 256
  - 256
  normalize_inputs: true
optim:
  lr_actor: 0.001
  lr_critic: 0.001
  max_grad_norm: null
  utd: 1.0
target:
  type: soft
  tau: 0.005
td3:
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 2
exploration:
  noise: gaussian
  sigma_init: 0.1
  sigma_end: 0.1
  annealing_frames: 1
