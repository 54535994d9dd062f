# @package _global_
# The DVL error scenarios of +experiment=scenarios on the simulator: train on missions 1-11 (turns,
# speed and depth changes), test on 12 (manoeuvring) and 13 (one straight leg at constant speed,
# where the filter's own calibration states are not observable).
#   python -m dvlprob +experiment=scenarios_sim && python -m dvlprob report --experiment scenarios_sim
defaults:
  - scenarios
  - override /data: sim

data:
  sim:
    straight: [13]
tracking:
  experiment: scenarios_sim
