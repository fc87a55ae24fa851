# MountainCarContinuous-v0 and its goal version: rl-baselines3-zoo's DDPG entry (300k steps,
# Ornstein-Uhlenbeck noise 0.5) over SB3's DDPG defaults where they differ from ddpg.yaml's
# (gamma 0.99, buffer 1e6, learning_starts 100: here 112, whole batches of 16). With ddpg.yaml's
# Gaussian 0.1 no run leaves the valley; the noise alone reaches the flag in 91 of 1,000
# episodes at OU 0.5, none at Gaussian 0.1 (experiments/mcc_exploration.py).
total_frames: 300_000
exploration:
  noise: ou
  sigma_init: 0.5
  sigma_end: 0.5
loss:
  gamma: 0.99
replay:
  capacity: 1_000_000
collector:
  init_random_frames: 112
