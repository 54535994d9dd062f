"""The calibration stage: the installation (lever arm, mounting, DVL clock) fitted on the training
trajectories, whether each trajectory accepts it, the data checks, the recorded DVL's correction and
the motion statistics (``dvlprob calibrate``, ``dvlprob check-data``)."""
