# The real Snapir AUV dataset (A-KIT upstream layout). Root: DVLPROB_DATA or ../shared/data/A-KIT.
name: akit
root: ${oc.env:DVLPROB_DATA,../shared/data/A-KIT}
train: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
test: [12, 13]
truth: dvl
# The DVL runs on a clock of its own (PROVENANCE.md, "The DVL's clock"): each trajectory's offset,
# 0.5-1.5 s, fitted against GT with the installation (dvlprob calibrate) before anything else, as
# the IMU files' clock was fixed (imu_fix.csv). none: one clock (the paper's setup); imu: no GT.
dvl_time_offsets: gt
# The DVL sits 1.9 m behind the IMU: its lever arm from the same calibration (docs/data.md says
# why not its mounting). configured: dvl.lever_arm_m as given.
installation: calibrated
imu_rate_hz: 100.0
dvl_rate_hz: 1.0
labels:             # the training labels of truth=smoothed (self-supervised; dvlprob.labels)
  source: smoother  # smoother | gt (GT at the DVL: the bound of any self-supervised label)
  aiding: [depth, position_fix]
  dvl_states: [scale_factor, misalignment, beam_bias]
  # check-data flags every training trajectory. 2, 3 and 10 only for their DVL-GT velocity RMS
  # (the DVL's lever arm in turns: an error of the beams, which labels should carry); their IMU
  # checks pass. The others fail the IMU checks (PROVENANCE.md: the rebuilt IMU disagrees with GT).
  include_flagged: [2, 3, 10]
