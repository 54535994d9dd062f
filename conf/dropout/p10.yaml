# @package dvl
# Missing-beam scenario (issue 9, conf/experiment/dropout.yaml): each beam of each ping missing with probability 0.1
scenario: p10
missing_beam_prob: 0.1
dead_beams: []
outages: []
