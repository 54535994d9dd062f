# @package dvl
# DVL error scenario: the DVL's true mounting is 1 deg of yaw off the configured one, typical of an
# uncalibrated install (alignment is the principal error of Doppler navigation once heading is good:
# Kinsey & Whitcomb 2007, IEEE JOE 32(2)); at 2 m/s a 0.035 m/s cross-track velocity error.
error: misalignment
true_mounting_deg: [0.0, 0.0, 1.0]
true_time_offset_s: 0.0
beam_scale: [0.0, 0.0, 0.0, 0.0]
noise_speed_coeff: 0.0
