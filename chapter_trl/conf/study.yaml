# A study: hydra multirun over (seed, cell, strategy), one recipe run per job (chapter_trl/study.py).
# The study file (study/<name>.yaml) names its cells; the sweep is made from them (below); a
# launcher config runs the jobs.
defaults:
  - study: paper
  - override hydra/launcher: local   # local (joblib), slurm (submitit) or ray_cluster
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

# set by the sweeper, one value each per job
seed: null
cell: null
strategy: null
# an ISO 8601 time from which no job starts (or resumes); running ones finish
# (chapter_trl/study.py: start_deadline)
start_before: null

hydra:
  mode: MULTIRUN
  sweeper:
    params:           # from the study's cells (chapter_trl/study.py: sweep_value); the first varies slowest
      seed: ${study_sweep:seed,${study}}
      cell: ${study_sweep:cell,${study}}
      strategy: ${study_sweep:strategy,${study}}
  sweep:
    dir: ${study.dir}/hydra   # hydra's multirun.yaml (and submitit's job logs)
    subdir: .
  output_subdir: null
  job:
    chdir: false
