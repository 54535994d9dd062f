# INS/DVL error-state EKF (dvlprob.nav.ekf). Schema and sources: dvlprob.config.EKFConfig.
enabled: true
accel_vrw_ug_rthz: 30.0
gyro_arw_dpsh: 0.01
accel_bias_rw_ug_rts: 1.0
gyro_bias_rw_dph_rts: 0.001
p0_velocity: 0.02
p0_attitude_deg: [0.02, 0.02, 0.02]
p0_accel_bias_ug: 100.0
p0_gyro_bias_dph: 0.05
covariance_interval_s: 1.0    # one interval per 1 Hz DVL window (see EKFConfig)
gate_probability: 0.999999   # chi-square innovation gate (see EKFConfig); null: off
update: velocity    # velocity (loosely coupled) | beams (tightly coupled, per received beam)
motion_constraint: true          # body y/z velocity ~ 0 on pings with fewer than 3 beams
constraint_std_mps: [0.234, 0.051]   # Snapir GT, trajectories 1-11 (dvlprob calibrate)
constraint_time_s: [28.6, 3.8]
