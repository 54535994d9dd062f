# @package _global_
# MOGPRSensor with the DVL's misalignment in its mean (mogpr_sensor_mounting) trained on GT labels:
# GT at the DVL under the run's installation (lever arm, clock offsets), on every training trajectory
# whose DVL agrees with GT (GT labels need no IMU). The learned answer to the real DVL's own error,
# judged against ls_calibrated (issue 26); the bound of mogpr_sensor_smoothed. GT's own error is
# correlated in time and lies in the beams' velocity space, so the kernel terms must help on held-out
# trajectories (term_selection=transfer) and R's beam noise is the error velocity's (noise_level).
defaults:
  - mogpr_sensor_mounting@estimator
estimator:
  term_selection: transfer
  noise_level: error_velocity
data:
  truth: smoothed
  labels:
    source: gt
