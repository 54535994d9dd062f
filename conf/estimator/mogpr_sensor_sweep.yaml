# MOGPRSensor as in mogpr_sensor.yaml, trained on every 2nd training ping (n = 2200), like
# mogpr_sweep, so that the paper sweep with it fits the 15 min budget on the 2-core machine.
defaults:
  - mogpr_sensor
subsample: 2
