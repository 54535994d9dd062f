# @package _global_
# The real DVL's own error (issue 26): no simulated bias or scale factor, so the beams carry the
# recorded DVL's error (against GT on its track: scale ~+0.25%, yaw ~-0.2 deg, -0.002 m/s
# vertically, docs/data.md) and beam noise 0.02; every per-ping score against GT at the DVL (data.reference=gt)
# with the clock offsets and the lever arm calibrated on the training trajectories (data=akit's
# installation and GT's velocity on its track, the same for every estimator). LS with its honest
# R, LS calibrated against GT (the classical answer: scale factor and mounting; and the linear 3x3
# and offset), MOGPRSensor on GT labels and on smoothed labels (the learned ones), train 1-11, test
# 12 and 13; the report adds the floor and the floor of the DVL corrected by the linear fit. Five
# jobs one after the other (each GP fit uses both cores): about 3 min on 2 cores.
#   python -m dvlprob +experiment=real_dvl && python -m dvlprob report --experiment real_dvl
#   python -m dvlprob +experiment=real_dvl hydra.mode=RUN estimator=ls_calibrated   (one run of it)
defaults:
  - override /data: akit

data:
  reference: gt
dvl:
  bias: 0.0
  scale_factor: 0.0
  noise_std: 0.02
tracking:
  experiment: real_dvl

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      estimator: ls_honest,ls_calibrated,ls_calibrated_linear,mogpr_sensor_gt,mogpr_sensor_smoothed
