# Least squares, eq. (eqn:99). covariance: constant = r_std^2 I (manufacturer figure, the paper's
# choice, Fig. mes_cov) or propagated = beam_noise_std^2 (T^T T)^-1 (the exact LS noise covariance).
defaults:
  - schema_ls
_target_: dvlprob.estimators.LeastSquares
name: ls
covariance: constant
r_std: 0.02
beam_noise_std: ${dvl.noise_std}
