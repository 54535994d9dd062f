# @package dvl
# Missing-beam scenario (issue 9, conf/experiment/dropout.yaml): beams 1 and 2 missing throughout (two beams: no LS solution)
scenario: dead12
missing_beam_prob: 0.0
dead_beams: [1, 2]
outages: []
