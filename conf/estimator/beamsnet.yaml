# BeamsNet (Cohen & Klein 2022). Schema and defaults: dvlprob.config.estimator.BeamsNetConfig.
defaults:
  - schema_beamsnet
_target_: dvlprob.estimators.BeamsNet
name: beamsnet
version: v2         # v2: current + 3 past beam samples (the paper's comparison) | v1: IMU windows
trainer:
  lr: 0.001
  betas: [0.9, 0.999]
  weight_decay: 0.0
  iterations: 300   # epochs
  batch_size: 64
  val_fraction: 0.1
  patience: 30
  seed: ${seed}
