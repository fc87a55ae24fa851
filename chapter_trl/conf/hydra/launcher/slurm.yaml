# SLURM through hydra's submitit launcher: one job an array task, 1 CPU each (the recipes run
# with 1 thread). Set your partition: hydra.launcher.partition=NAME (and account, qos ...).
defaults:
  - submitit_slurm

cpus_per_task: 1
tasks_per_node: 1
mem_gb: 4
timeout_min: 240        # the longest cells (FetchReach, BitFlip-64) take under 1 h at 1 core
array_parallelism: 256
# a preempted or timed-out job is requeued; the study resumes it from its checkpoint
max_num_timeout: 3
