# A Ray cluster through hydra's Ray launcher (named apart from its own "ray" config) (pip install hydra-ray-launcher): 1 CPU a job.
# ray.init's address: hydra.launcher.ray.init.address=auto to join a running cluster.
defaults:
  - ray

ray:
  init:
    address: null
  remote:
    num_cpus: 1
