# @package dvl
# DVL error scenario (issue 19, conf/experiment/scenarios.yaml): eq. (eqn:7) only, a calibrated
# install (the true mounting is the configured one), equal beams, constant beam noise.
error: eqn7
true_mounting_deg: null
true_time_offset_s: 0.0
beam_scale: [0.0, 0.0, 0.0, 0.0]
noise_speed_coeff: 0.0
