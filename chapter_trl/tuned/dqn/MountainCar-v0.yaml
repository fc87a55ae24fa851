# MountainCar-v0 and its goal version: rl-baselines3-zoo's DQN hyperparameters for MountainCar-v0
# (lr 4e-3, batch 128, buffer 1e4, gamma 0.98, target update every 600 env steps = 300 updates
# at utd 0.5, eps to 0.07 over the first 20% of 120k steps). Measured in the README.
total_frames: 120_000
optim:
  lr: 4.0e-3
replay:
  batch_size: 128
  capacity: 10_000
loss:
  gamma: 0.98
target:
  hard_every: 300
exploration:
  eps_end: 0.07
  annealing_frames: 24_000
