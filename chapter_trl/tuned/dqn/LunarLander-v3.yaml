# LunarLander-v3 and its goal version: rl-baselines3-zoo's DQN hyperparameters (lr 6.3e-4, batch 128, buffer 5e4, gamma 0.99,
# target update every 250 env steps = 250 updates at train_freq 4 / gradient_steps -1 = utd 1,
# eps to 0.1 over the first 12% of 1e5 steps, [256, 256]). The zoo starts learning at once; here the
# first 1,024 frames are random (eps is ~1 then anyway).
total_frames: 100_000
optim:
  lr: 6.3e-4
  utd: 1.0
replay:
  batch_size: 128
  capacity: 50_000
loss:
  gamma: 0.99
target:
  hard_every: 250
exploration:
  eps_end: 0.1
  annealing_frames: 12_000
