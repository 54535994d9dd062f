# MOGPR (paper sections MOGPR, Proposed Approach). Schema and defaults: dvlprob.config.estimator.MOGPRConfig.
defaults:
  - schema_mogpr
_target_: dvlprob.estimators.MOGPR
name: mogpr
kernels: [rbf, matern32, rq]
ard: true
mean: zero          # zero (the paper) | ls (GP on the LS residual: falls back to LS off the data)
noise: per_task     # per_task (gpytorch default) | shared (one sigma_n, the paper's parameter vector)
covariance: predictive  # predictive (latent + noise) | latent (the paper's cov(f*))
inference: auto     # auto (exact up to 5,000 pings, sparse above) | exact | sparse | sgpr | svgp
inducing: 512       # inducing points of sparse inference (k-means initialised)
engine: fast        # fast exact path | gpytorch (plain autograd, the reference)
cache_rank: 256     # prediction cache rank; 0 = exact O(n^2) variance per ping
subsample: 1
start_pings: 1100  # a cold L-BFGS fit first converges on every (n // 1100)-th ping, then on all (null = from the init)
beam_pitch_deg: ${dvl.beam_pitch_deg}
trainer:
  optimizer: lbfgs  # lbfgs (to convergence) | adam (the paper's fit: lr 0.1, a budget of 50 iterations)
  tolerance_grad: 1.0e-5
  tolerance_change: 1.0e-9
  lr: 0.1
  betas: [0.9, 0.999]
  weight_decay: 0.0
  iterations: 100   # L-BFGS: at most (GP_LBFGS_ITERATIONS); Adam: the budget (the paper: 50)
  batch_size: null
  val_fraction: 0.0
  patience: null
  seed: ${seed}
