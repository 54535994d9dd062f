# @package _global_
# A vehicle's own logs: a folder of the dvlprob-log layout (docs/own_vehicle.md), made by
# `python -m dvlprob import-log BAG --out DIR --mission NAME ...` or `python -m dvlprob export-log data=akit --out DIR`.
# Schema: dvlprob.config.DataConfig. The DVL's beam geometry and installation are the vehicle's,
# from DIR/vehicle.json (the ${vehicle:...} resolver, dvlprob.config.registry; data comes after dvl
# in conf/config.yaml, so these win over dvl/janus.yaml, and a command-line dvl.* over them).
data:
  name: log
  root: ${oc.env:DVLPROB_LOG,runs/log}
  train: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]   # mission numbers or names (dvlprob.data.logfolder)
  test: [12, 13]
  truth: dvl
  reference: dvl
  beams: recorded          # recorded (the log's own beams) | synthesized (eq. 7 on the truth velocity)
  start: null              # [lat_deg, lon_deg, alt_m] of a mission without GT and position fixes
  start_heading_deg: null  # its heading when its IMU reports no orientation
  dvl_time_offsets: none   # none | gt | imu (a mission without GT falls back to imu)
  installation: configured
  gt_velocity: recorded
  imu_rate_hz: 100.0       # A-KIT's readers' rates; a log's own are in vehicle.json
  dvl_rate_hz: 1.0
  labels:
    source: smoother
    aiding: [depth, position_fix]
    dvl_states: [scale_factor, misalignment, beam_bias]
    include_flagged: []
dvl:
  beam_unit_vectors: ${vehicle:${data.root},beam_unit_vectors}
  lever_arm_m: ${vehicle:${data.root},lever_arm_m}
  mounting_deg: ${vehicle:${data.root},mounting_deg}
