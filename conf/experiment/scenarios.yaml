# @package _global_
# DVL error scenarios (issue 19): each scenario of conf/dvl_error x {LS (honest R), LS
# self-calibrating, MOGPRSensor on the paper's labels (eq. (eqn:7)'s mean; with the misalignment
# in it; with a speed-dependent beam noise), MOGPRSensor on smoothed labels (no reference velocity;
# the misalignment in its mean), BeamsNet, MOGPR}, A-KIT, bias 0.011, scale 0.01, noise 0.02
# (32 configurations; the oracle removes each scenario's true error, so "x% of the oracle" keeps its
# meaning). On the simulator, with a straight constant-speed test mission: +experiment=scenarios_sim.
#   python -m dvlprob +experiment=scenarios && python -m dvlprob report --experiment scenarios
defaults:
  - override /data: akit
  - override /hydra/launcher: local   # joblib on 2 cores: conf/hydra/launcher/local.yaml

dvl:
  bias: 0.011
  scale_factor: 0.01
  noise_std: 0.02
tracking:
  experiment: scenarios
figures: false

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      +dvl_error: eqn7,misalignment,beam_scale,speed_noise
      estimator: ls_honest,ls_selfcal,mogpr_sensor_sweep,mogpr_sensor_mounting,mogpr_sensor_speed,mogpr_sensor_smoothed,beamsnet,mogpr_sweep
