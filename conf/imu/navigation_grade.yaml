# The vehicle's IMU: its full scale, beyond which a sample is dropped and counted (dvlprob.nav.checks).
# Schema: dvlprob.config.imu.IMUConfig. Honeywell HG9900's brochure (N61-1638-000-000).
accel_range_g: 30.0     # accelerometer full scale [g]
gyro_range_dps: 800.0   # gyro full scale [deg/s]
