# @package dvl
# Missing-beam scenario (issue 9, conf/experiment/dropout.yaml): all four beams on every ping
scenario: none
missing_beam_prob: 0.0
dead_beams: []
outages: []
