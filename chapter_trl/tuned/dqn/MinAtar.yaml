# The MinAtar games (MinAtar/<Game> and -v1): the MinAtar paper's DQN (Young & Tian 2019; its examples/dqn.py): one
# 3x3 conv with 16 channels then 128 units, centred RMSprop (lr 2.5e-4, gradient and
# squared-gradient momentum 0.95, min squared gradient 0.01), Huber loss, gamma 0.99, batch 32,
# buffer 1e5, a hard target copy every 1,000 updates, 5,000 random frames first, epsilon 1 -> 0.1
# over 1e5 frames, one update every frame, 5e6 frames. The update is the lean loss's, compiled
# whole (optim.compile: needs a C++ compiler; optim.compile=false runs it eagerly), its large
# products in numpy's OpenBLAS on AMD CPUs (loss.matmul_precision: auto). One difference from the
# paper's examples/dqn.py: its epsilon anneals from the end of the 5,000 random frames, ours from
# frame 0 (exploration.annealing_frames counts every frame), so ours reaches 0.1 5,000 frames sooner.
# The repository's learning-curve figure is not at this lr for every game: each curve is at its
# game's best step size in the paper's sweep (Breakout 2^-9, Asterix and Seaquest 2^-13;
# study=minatar_stepsize runs the first two, docs/findings.md sets them beside the curves).
total_frames: 5_000_000
collector:
  frames_per_batch: 1
  init_random_frames: 5000
network:
  type: minatar_cnn
  hidden: [128]
optim:
  optimizer: rmsprop
  lr: 2.5e-4
  rmsprop_alpha: 0.95
  rmsprop_eps: 0.01
  # no rmsprop_momentum: the paper's "gradient momentum 0.95" (Nature DQN's) is the decay of the
  # centred RMSprop's mean gradient, which torch's centred RMSprop ties to alpha; torch's
  # momentum is heavy-ball momentum, which examples/dqn.py does not pass (kenjyoung/MinAtar#37,
  # google-deepmind/dqn#5)
  rmsprop_centered: true
  max_grad_norm: null
  utd: 1.0
  compile: true
loss:
  lean: true
  matmul_precision: auto
  loss_function: smooth_l1
  gamma: 0.99
replay:
  capacity: 100_000
  batch_size: 32
target:
  type: hard
  hard_every: 1000
exploration:
  eps_init: 1.0
  eps_end: 0.1
  annealing_frames: 100_000
eval:
  every_frames: 50_000
  episodes: 10
