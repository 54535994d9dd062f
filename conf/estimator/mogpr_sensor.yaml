# MOGPRSensor: the GP as the DVL's forward error model, velocity -> beam residual, inverted per
# ping by weighted Gauss-Newton (dvlprob.estimators.mogpr.sensor). Schema: dvlprob.config.estimator.MOGPRSensorConfig.
defaults:
  - schema_mogpr_sensor
_target_: dvlprob.estimators.MOGPRSensor
name: mogpr_sensor
kernels: [rbf, matern32, rq]
ard: true
max_lengthscale: null
noise: shared       # shared (one sigma_n for the four beams) | per_task
noise_model: constant   # constant | speed (beam noise std grows with |v|, profile fitted to the residuals)
noise_level: likelihood # likelihood (the GP's sigma_n) | error_velocity (the beams' own noise, without the label's error)
linear_mean: common # common (eq. 7: one scale factor and bias for all beams) | per_beam
term_selection: bic # bic (drop kernel terms and mean weights the data do not support) | transfer (bic, then only terms that help held-out trajectories) | none
inference: auto     # auto (exact up to 5,000 pings, sparse above) | exact | sparse | sgpr | svgp
inducing: 512       # inducing points of sparse inference (k-means initialised)
engine: fast        # fast exact path | gpytorch (plain autograd, the reference)
cache_rank: 256     # prediction cache rank; 0 = exact O(n^2) variance per ping
subsample: 1
start_pings: 1100  # a cold L-BFGS fit first converges on every (n // 1100)-th ping, then on all (null = from the init)
beam_pitch_deg: ${dvl.beam_pitch_deg}
gn_max_iterations: 10
gn_tolerance: 1.0e-6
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
