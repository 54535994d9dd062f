# @package _global_
# The paper's sweep (section Performance): bias 0.001..0.011 m/s on all four beams, noise 0.02,
# zero scale factor, LS / BeamsNet / MOGPR (the paper's rows) and MOGPRSensor with LS at the same
# honest R policy beside it, train 1-11, test 12 and 13, every model on all training pings (the
# paper's n = 4400). One bias level per batch (max_batch_size: the five estimators): the first
# level's GP fits run cold, each later level's start from the level before (store.WarmSpot; L-BFGS
# to the same criterion), so no fit waits for another that runs beside it.
#   make reproduce        (= python -m dvlprob +experiment=paper)
# On a SLURM cluster, the same sweep with no code change (the cluster extra, which make install installs):
#   python -m dvlprob +experiment=paper hydra/launcher=slurm hydra.launcher.partition=<p>
defaults:
  - override /data: akit
  - override /hydra/launcher: local   # joblib on 2 cores: conf/hydra/launcher/local.yaml

data:
  # the paper's own setup: one clock for the DVL, GT and the IMU, GT at its own point and its
  # velocity as recorded (as in the paper, unlike data=akit's defaults, docs/data.md); the report
  # says so
  dvl_time_offsets: none
  installation: configured
  gt_velocity: recorded
dvl:
  noise_std: 0.02
  scale_factor: 0.0
tracking:
  experiment: paper

hydra:
  mode: MULTIRUN
  sweeper:
    max_batch_size: 5
    params:
      dvl.bias: 0.001,0.003,0.005,0.007,0.009,0.011
      estimator: mogpr,mogpr_sensor,beamsnet,ls,ls_honest
