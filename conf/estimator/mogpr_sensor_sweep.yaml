# MOGPRSensor as in mogpr_sensor.yaml, trained on every 2nd training ping (n = 2200), like
# mogpr_sweep, for the experiments that train many models (calibration, dropout, scenarios). The
# paper sweep trains on all pings (n = 4400).
defaults:
  - mogpr_sensor
subsample: 2
