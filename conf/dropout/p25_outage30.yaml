# @package dvl
# Missing-beam scenario (issue 9, conf/experiment/dropout.yaml): probability 0.25 per beam and the 30 s outage from 150 s (issue 9's main case)
scenario: p25_outage30
missing_beam_prob: 0.25
dead_beams: []
outages: [[150, 30]]
