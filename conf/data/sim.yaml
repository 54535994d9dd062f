# Built-in mission simulator: writes n_trajectories Snapir-like missions of duration_s each in the A-KIT layout under
# root/sim-<config key>/ on first use, then reads them like A-KIT. Schema: dvlprob.config.SimConfig.
name: sim
root: runs/sim
train: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
test: [12, 13]
truth: dvl
reference: dvl     # what per-ping scores judge against: dvl (the recorded DVL, the paper's) | gt (GT at the DVL)
dvl_time_offsets: none   # none | gt | imu: each trajectory's DVL clock offset (dvlprob.calibration.installation)
installation: configured # configured (dvl.lever_arm_m) | calibrated (dvlprob calibrate on data.train)
gt_velocity: recorded    # recorded | track (GT's velocity scaled and turned onto GT's positions)
beams: synthesized       # synthesized (eq. 7 on the truth velocity) | recorded (the simulated DVL's own beams)
imu_rate_hz: 100.0
dvl_rate_hz: 1.0
sim:
  n_trajectories: 13
  duration_s: 400.0
  imu_rate_hz: 100.0
  gt_samples: null    # one GT/DVL sample per second of duration_s (A-KIT: 400 over 400 s)
  manoeuvres: [turn, speed, depth]   # [] : one straight leg at constant speed and depth
  straight: []        # missions flown as one straight leg whatever manoeuvres says, e.g. [13]
  speed_min: 1.0
  speed_max: 2.5
  dvl_noise_std: 0.0
  dvl_time_offset_s: ${dvl.true_time_offset_s}   # the simulated DVL's clock offset
  lever_arm_m: ${dvl.lever_arm_m}
  mounting_deg: ${dvl.mounting_deg}
  seed: 0
  beams: null         # the DVL's recorded beams: set from dvl.* when data.beams=recorded (config.load)
  imu_errors:
    enabled: true
    gyro_bias_dph: 0.01
    gyro_arw_dpsh: 0.002
    accel_bias_ug: 50.0
    accel_vrw_ug_rthz: 30.0
    quantization: 0.0
labels:             # the training labels of truth=smoothed (self-supervised; dvlprob.labels)
  source: smoother  # smoother | gt (GT at the DVL: the bound of any self-supervised label)
  aiding: [depth, position_fix]
  dvl_states: [scale_factor, misalignment, beam_bias]
  include_flagged: []
