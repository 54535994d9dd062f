# @package _global_
# The paper's sweep (section Performance): bias 0.001..0.011 m/s on all four beams, noise 0.02,
# zero scale factor, LS / BeamsNet / MOGPR (the paper's rows) and MOGPRSensor with LS at the same
# honest R policy beside it, train 1-11, test 12 and 13.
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
    params:
      estimator: ls,beamsnet,mogpr_sweep,mogpr_sensor_sweep,ls_honest
      dvl.bias: 0.001,0.003,0.005,0.007,0.009,0.011
