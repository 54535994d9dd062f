# The real Snapir AUV dataset (A-KIT upstream layout). Root: DVLPROB_DATA or ../shared/data/A-KIT.
name: akit
root: ${oc.env:DVLPROB_DATA,../shared/data/A-KIT}
train: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
test: [12, 13]
truth: dvl
beams: synthesized # A-KIT records no beams: eq. (7) on the truth velocity (the paper's)
reference: dvl     # what per-ping scores judge against: dvl (the recorded DVL, the paper's) | gt (GT at the DVL)
# GT's velocity disagrees with GT's positions by -0.8% to +0.5% in scale per trajectory: put on its
# track (docs/data.md), against which the DVL has one error on every trajectory. recorded: as the file.
gt_velocity: track
# The DVL runs on a clock of its own (PROVENANCE.md, "The DVL's clock"): each trajectory's offset,
# 0.5-1.5 s, fitted against GT with the installation (dvlprob calibrate) before anything else, as
# the IMU files' clock was fixed (imu_fix.csv). none: one clock (the paper's setup); imu: no GT.
dvl_time_offsets: gt
# GT's reference point is 1.9 m ahead of the IMU, where the DVL sits: GT's point from the same
# calibration, GT moved to the IMU (docs/data.md). configured: data.gt_lever_arm_m as given.
installation: calibrated
imu_rate_hz: 100.0
dvl_rate_hz: 1.0
labels:             # the training labels of truth=smoothed (self-supervised; dvlprob.labels)
  source: smoother  # smoother | gt (GT at the DVL: the bound of any self-supervised label)
  aiding: [depth, position_fix]
  dvl_states: [scale_factor, misalignment, beam_bias]
  # With the clock offsets and GT at the IMU, check-data passes 2, 3 and 10 (docs/data.md), the
  # smoother's training set; the others fail the IMU checks (PROVENANCE.md: the rebuilt IMU
  # disagrees with GT), which GT labels (source: gt) do not need: they use 1-8 and 10.
  include_flagged: []
