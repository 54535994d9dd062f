"""Strapdown INS mechanization and the INS/DVL error-state EKF."""
