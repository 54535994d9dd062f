# @package _global_
# The classical answer to the DVL's own error (issue 26): LS with its scale factor and misalignment
# calibrated against GT on the training trajectories (GT at the DVL under the run's installation:
# lever arm and clock offsets) and applied as fixed corrections; what a navigation engineer does
# after a calibration run. GT labels need no IMU: every training trajectory whose DVL agrees with GT
# (check-data's DVL check).
defaults:
  - ls_corrected@estimator
data:
  truth: smoothed
  labels:
    source: gt
