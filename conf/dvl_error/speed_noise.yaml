# @package dvl
# DVL error scenario: beam noise whose std grows with the speed, noise_std + c |v| with c = 0.01
# (the noise doubles from 0.02 m/s at rest to 0.04 m/s at 2 m/s): the Doppler spectrum broadens with
# the speed across the beam (beam broadening; Brumley et al. 1991, IEEE JOE 16(4)). Where a learned
# variance should give a better R than a constant one.
error: speed_noise
true_mounting_deg: null
true_time_offset_s: 0.0
beam_scale: [0.0, 0.0, 0.0, 0.0]
noise_speed_coeff: 0.01
