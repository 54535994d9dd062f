# MOGPRSensor as in mogpr_sensor_sweep.yaml with a beam noise that grows with the speed: its std
# factor a + c |v| fitted to the training residuals (estimator.noise_model=speed), so that R follows
# a DVL whose noise grows with speed (conf/dvl_error/speed_noise.yaml).
defaults:
  - mogpr_sensor_sweep
noise_model: speed
