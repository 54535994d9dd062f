# @package dvl
# Missing-beam scenario (issue 9, conf/experiment/dropout.yaml): each beam of each ping missing with probability 0.25
scenario: p25
missing_beam_prob: 0.25
dead_beams: []
outages: []
