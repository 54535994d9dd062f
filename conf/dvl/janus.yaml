# Janus "x" DVL: beam pitch and the beam error model of eq. (eqn:7), the paper's worst case.
beam_pitch_deg: 20.0
bias: 0.011
scale_factor: 0.0
noise_std: 0.02
