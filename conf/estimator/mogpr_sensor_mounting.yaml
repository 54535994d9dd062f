# MOGPRSensor as in mogpr_sensor_sweep.yaml with the DVL's misalignment in its linear mean
# (estimator.linear_mean=mounting: eq. (eqn:7)'s common scale factor and bias and three small
# angles), for an install whose mounting is not calibrated (conf/dvl_error/misalignment.yaml).
defaults:
  - mogpr_sensor_sweep
linear_mean: mounting
