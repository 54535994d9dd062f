# @package dvl
# Missing-beam scenario (issue 9, conf/experiment/dropout.yaml): beam 3 missing throughout (three beams: LS still has a solution)
scenario: dead3
missing_beam_prob: 0.0
dead_beams: [3]
outages: []
