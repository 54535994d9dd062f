"""IMU error units to SI, shared by the simulator and the EKF configs."""

import numpy as np

#: Standard gravity [m/s^2] (the micro-g definition).
G0 = 9.80665
UG = 1e-6 * G0  # micro-g -> m/s^2
DEG_PER_HOUR = np.deg2rad(1.0) / 3600.0  # deg/h -> rad/s
DEG_PER_SQRT_HOUR = np.deg2rad(1.0) / 60.0  # deg/sqrt(h) -> rad/sqrt(s)
