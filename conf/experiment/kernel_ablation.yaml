# @package _global_
# MOGPR kernel ablation at the paper's worst bias: each kernel alone, each pair, all three,
# with ARD on and off (14 configurations).   python -m dvlprob +experiment=kernel_ablation
defaults:
  - override /data: akit
  - override /estimator: mogpr_sweep
  - override /hydra/launcher: local   # joblib on 2 cores: conf/hydra/launcher/local.yaml

dvl:
  bias: 0.011
  noise_std: 0.02
tracking:
  experiment: kernel_ablation

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      estimator.kernels: "[rbf],[matern32],[rq],[rbf,matern32],[rbf,rq],[matern32,rq],[rbf,matern32,rq]"
      estimator.ard: true,false
