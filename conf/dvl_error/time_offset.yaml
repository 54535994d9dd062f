# @package dvl
# DVL error scenario (issue 24): the simulated DVL's clock runs 0.7 s behind GT's and the IMU's (its
# sample stamped t is the velocity at t + 0.7 s; A-KIT's DVL: 0.5-1.5 s, PROVENANCE.md); data=sim
# only. At 0.05 m/s^2 along track that is 0.035 m/s, in a 3 deg/s turn at 2 m/s 0.07 m/s across.
error: time_offset
true_mounting_deg: null
true_time_offset_s: 0.7
beam_scale: [0.0, 0.0, 0.0, 0.0]
noise_speed_coeff: 0.0
