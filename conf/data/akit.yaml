# The real Snapir AUV dataset (A-KIT upstream layout). Root: DVLPROB_DATA or ../shared/data/A-KIT.
name: akit
root: ${oc.env:DVLPROB_DATA,../shared/data/A-KIT}
train: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
test: [12, 13]
truth: dvl
imu_rate_hz: 100.0
dvl_rate_hz: 1.0
