# @package _global_
# ls_calibrated with the linear correction: a 3x3 matrix and an offset fitted against GT (12
# parameters: also the DVL's constant offset and cross-axis terms).
defaults:
  - ls_calibrated
estimator:
  correction: linear
