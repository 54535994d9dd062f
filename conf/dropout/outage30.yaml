# @package dvl
# Missing-beam scenario (issue 9, conf/experiment/dropout.yaml): one 30 s outage of all beams from 150 s
scenario: outage30
missing_beam_prob: 0.0
dead_beams: []
outages: [[150, 30]]
