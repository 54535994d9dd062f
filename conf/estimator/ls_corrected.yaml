# LS with a correction of the DVL's systematic error fitted on the run's training labels and applied
# as a fixed one (dvlprob.estimators.ls_calibrated, dvlprob.calibration.correction): mounting = scale factor and
# misalignment (the classical DVL calibration), linear = a 3x3 matrix and an offset. On GT labels it
# is ls_calibrated. Schema: dvlprob.config.estimator.CalibratedLSConfig.
defaults:
  - schema_ls_calibrated
_target_: dvlprob.estimators.CalibratedLeastSquares
name: ls_calibrated
covariance: propagated  # the honest R of ls_honest, corrected with the fit
r_std: 0.02
beam_noise_std: ${dvl.noise_std}
correction: mounting    # mounting | linear
