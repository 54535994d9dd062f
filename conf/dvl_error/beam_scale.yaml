# @package dvl
# DVL error scenario: one scale error per beam, from transducer beam-angle errors of 0.05-0.15 deg
# (a beam's along-beam velocity scales by cot(20 deg) d(theta) = 2.75 d(theta) for a pitch error
# d(theta) [rad]: 0.1 deg is 0.5%). Unequal, so that they are not one common scale factor.
error: beam_scale
true_mounting_deg: null
true_time_offset_s: 0.0
beam_scale: [0.006, -0.002, 0.004, -0.008]
noise_speed_coeff: 0.0
