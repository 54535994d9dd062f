# @package _global_
# Calibration scenario (issue 8): what a learned DVL model brings to a good INS is calibration of
# the systematic beam errors. Scale factor 0, 0.005, 0.01 x bias 0.001, 0.011 x {LS (honest R),
# LS self-calibrating (ls_selfcal: DVL states in the filter, no training data), MOGPR, MOGPRSensor,
# BeamsNet}, noise 0.02, train 1-11, test 12 and 13 (30 configurations).
#   python -m dvlprob +experiment=calibration && python -m dvlprob report --experiment calibration
defaults:
  - override /data: akit
  - override /hydra/launcher: local   # joblib on 2 cores: conf/hydra/launcher/local.yaml

dvl:
  noise_std: 0.02
tracking:
  experiment: calibration

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      estimator: ls_honest,ls_selfcal,mogpr_sweep,mogpr_sensor_sweep,beamsnet
      dvl.scale_factor: 0.0,0.005,0.01
      dvl.bias: 0.001,0.011
