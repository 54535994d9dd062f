# @package _global_
# Missing beams and outages (issue 9): each scenario of conf/dropout x {LS (honest R), MOGPRSensor}
# x {velocity, beams} update, A-KIT, bias 0.011, noise 0.02 (28 configurations).
#   python -m dvlprob +experiment=dropout && python -m dvlprob report --experiment dropout
defaults:
  - override /data: akit
  - override /hydra/launcher: local   # joblib on 2 cores: conf/hydra/launcher/local.yaml

dvl:
  bias: 0.011
  noise_std: 0.02
tracking:
  experiment: dropout

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      +dropout: none,p10,p25,dead3,dead12,outage30,p25_outage30
      estimator: ls_honest,mogpr_sensor_sweep
      ekf.update: velocity,beams
