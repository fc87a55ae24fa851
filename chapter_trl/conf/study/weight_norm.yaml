# @package _global_
# PER's importance weights normalised by the whole buffer's largest weight (TorchRL's choice,
# replay.weight_norm=buffer) instead of the sampled batch's (the default): the weights collapse to
# ~1e-3 and the update with them. study=paper ran this way before the default changed; its p and ph
# runs of these cells are kept here (the same config hash: buffer is the key's neutral value).
#   python -m chapter_trl study study=weight_norm     then   python -m chapter_trl.report results/weight_norm
study:
  name: weight_norm
  dir: results/weight_norm
  seeds: 5
  run:
    stop_on_convergence: false
    logger: {progress: false}
    checkpoint: {every_frames: 10_000, keep_final: false}
    replay: {weight_norm: buffer}
  cells:
    CartPole-v1:
      recipe: dqn
      strategies: [p]
      overrides: {total_frames: 50_000}
    LunarLander-v3-goal:
      recipe: dqn
      strategies: [p, ph]
      overrides: {total_frames: 100_000}
