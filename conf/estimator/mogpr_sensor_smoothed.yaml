# @package _global_
# MOGPRSensor (as mogpr_sensor_mounting) trained without a reference velocity: its labels are the
# RTS-smoothed velocity of the self-calibrating filter on each training trajectory's own beams and
# IMU, with depth and USBL-like fixes (data.truth=smoothed, data.labels; dvlprob.labels, issue 19).
# The misalignment is in its mean: a vehicle without a reference has an uncalibrated install.
defaults:
  - mogpr_sensor_mounting@estimator
data:
  truth: smoothed
