# Janus "x" DVL: beam pitch and the beam error model of eq. (eqn:7), the paper's worst case.
beam_pitch_deg: 20.0
beam_unit_vectors: null   # a recorded DVL's own beam unit vectors (4 x 3, FRD); null: the Janus x of beam_pitch_deg
bias: 0.011
scale_factor: 0.0
noise_std: 0.02
scenario: none      # missing-beam scenario name (conf/dropout sets it with the keys below)
missing_beam_prob: 0.0
dead_beams: []      # 1-based beam numbers missing for the whole run, e.g. [1, 2]
outages: []         # [[start_s, duration_s], ...] with all beams missing
max_speed_mps: 10.0             # a faster DVL sample is a missing ping (the Workhorse's range, RDI's bad marker)
time_offset_s: 0.0              # added to each trajectory's DVL clock offset (data.dvl_time_offsets) [s]
lever_arm_m: [0.0, 0.0, 0.0]    # DVL position from the IMU, body frame [m]
mounting_deg: [0.0, 0.0, 0.0]   # DVL frame roll, pitch, yaw in the body frame [deg]
error: eqn7         # DVL error scenario name (conf/dvl_error sets it with the keys below)
true_mounting_deg: null        # the DVL frame's true roll, pitch, yaw [deg]; null: mounting_deg
true_time_offset_s: 0.0        # the simulated DVL's clock offset [s] (data=sim)
beam_scale: [0.0, 0.0, 0.0, 0.0]   # scale error per beam [-]
noise_speed_coeff: 0.0         # beam noise std = noise_std + c |v|
