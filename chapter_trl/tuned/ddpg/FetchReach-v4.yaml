# FetchReach-v4 (and nothing else): the HER paper's input normalisation, wider networks, a short
# random warm-up (Fetch episodes are 50 steps) and frequent evals. Measured in the README.
total_frames: 10_000
network:
  normalize_inputs: true
  hidden: [256, 256]
collector:
  init_random_frames: 1008
eval:
  every_episodes: 10
