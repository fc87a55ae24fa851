# Local runs through hydra's joblib launcher: 2 jobs at a time on these 2-core machines, each
# run with 1 thread (num_threads in common.yaml). More cores: hydra.launcher.n_jobs=N.
defaults:
  - joblib

n_jobs: 2
