# LS with its honest R: the propagated covariance beam_noise_std^2 (T^T T)^-1 of eq. (eqn:99), the
# R policy every estimator with its own covariance is compared at (issue 8). Schema: LSConfig.
defaults:
  - ls
covariance: propagated
