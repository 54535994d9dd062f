"""The exact multitask GP that both MOGPR estimators train: standardised inputs X (n, d) to
outputs Y (n, t), B = I (eq. (Kronecker)), the configured sum of ARD kernels, a linear mean
held fixed during training, hyperparameters by Adam on the exact NLL (fast path or plain
gpytorch), and the precomputed posterior (eqs. (mean_gpr), (cov_gpr)) for prediction.

The estimators own what their inputs and outputs mean; this module only fits and predicts.
"""

from __future__ import annotations

import gpytorch
import torch

from dvlprob.config import GPConfig
from dvlprob.estimators.mogpr.cache import KernelSpec, PosteriorCache
from dvlprob.estimators.mogpr.fast import ExactNLL, Workspace
from dvlprob.estimators.mogpr.model import LinearMean, MOGPRModel, data_kernel, likelihood, noise_variances, scale_kernels
from dvlprob.estimators.training import History, fit

DTYPE = torch.float64
#: Initial hyperparameters, in standardised units, as (lengthscale, outputscale / v) per kernel
#: and noise / v, where v is the mean variance of the residual targets (targets minus the mean
#: function). Chosen on A-KIT (trajectories 1-11, bias 0.011) so that 50 Adam steps (lr 0.1)
#: reach the loss of 300 steps; with gpytorch's defaults (noise 0.69) 50 steps leave the noise
#: near 0.7 and the model useless.
#: - ``near_linear`` (MOGPR, zero mean): the GP itself carries the near-linear beam-to-velocity
#:   map, which takes long lengthscales and large signal variance (RBF, RQ); Matern 3/2 starts
#:   as the short-range term (it is given the long-range role when it is the only kernel).
#: - ``residual`` (MOGPR with the LS mean, MOGPRSensor): what is left after a linear mean is
#:   local and small: unit lengthscales, mostly noise.
INIT = {
    "near_linear": {"long": (12.0, 4.0), "short": (1.0, 0.01), "noise": 0.02},
    "residual": {"long": (1.0, 0.1), "short": (1.0, 0.1), "noise": 0.5},
}
INIT_RQ_ALPHA = 1.0  # the paper's RQ exponent


def build_model(X: torch.Tensor, Y: torch.Tensor, mean: LinearMean, cfg: GPConfig, init: str) -> MOGPRModel:
    """The gpytorch model on X (n, d), Y (n, t) with the initial hyperparameters ``INIT[init]``."""
    kernel = data_kernel(list(cfg.kernels), cfg.ard, X.shape[1], cfg.max_lengthscale)
    model = MOGPRModel(X, Y, likelihood(cfg.noise, Y.shape[1]), kernel, mean).to(DTYPE)
    start = INIT[init]
    with torch.no_grad():
        v = float((Y - mean(X)).var(0).mean())
        for name, term in zip(cfg.kernels, scale_kernels(model.kernel)):
            short = name == "matern32" and len(cfg.kernels) > 1
            lengthscale, scale = start["short" if short else "long"]
            if cfg.max_lengthscale is not None:  # start inside a bounded range
                lengthscale = min(lengthscale, 0.5 * cfg.max_lengthscale)
            term.base_kernel.lengthscale = lengthscale
            term.outputscale = scale * v
            if name == "rq":
                term.base_kernel.alpha = INIT_RQ_ALPHA
        lik = model.likelihood
        if lik.has_task_noise:  # split between the per-output and the global noise
            lik.task_noises = torch.full((Y.shape[1],), start["noise"] * v / 2, dtype=DTYPE)
            lik.noise = start["noise"] * v / 2
        else:
            lik.noise = start["noise"] * v
    return model


def kernel_hyperparameters(model: MOGPRModel, kernels: list[str]) -> list[tuple[str, torch.Tensor, torch.Tensor, torch.Tensor | None]]:
    """(kind, lengthscale (1, d), outputscale, alpha or None) per kernel term, differentiable."""
    out = []
    for name, term in zip(kernels, scale_kernels(model.kernel)):
        base = term.base_kernel
        out.append((name, base.lengthscale, term.outputscale, base.alpha if name == "rq" else None))
    return out


def fast_nll(model: MOGPRModel, kernels: list[str], workspace: Workspace | None = None) -> torch.Tensor:
    """gpytorch's training loss ``-mll = NLL / (n t)`` through the fast exact path."""
    X, Y = model.train_inputs[0], model.train_targets
    R = Y - model.mean_module(X)
    hyper: list[torch.Tensor] = []
    for kind, ls, s, alpha in kernel_hyperparameters(model, kernels):
        hyper += [ls, s] + ([alpha] if kind == "rq" else [])
    ws = workspace if workspace is not None else Workspace(X.shape[0], X.dtype)
    return ExactNLL.apply(X, R, noise_variances(model.likelihood), not model.likelihood.has_task_noise,
                          tuple(kernels), ws, *hyper) / Y.numel()


def gpytorch_loss(model: MOGPRModel) -> torch.Tensor:
    """The reference loss: plain gpytorch, exact (Cholesky at any size)."""
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
    with gpytorch.settings.max_cholesky_size(10**7):
        return -mll(model(*model.train_inputs), model.train_targets)


def train(model: MOGPRModel, cfg: GPConfig, progress: bool = False, desc: str = "gp") -> History:
    """Adam on the exact NLL with the configured engine; the n x n buffers are freed after."""
    if cfg.engine == "fast":
        ws = Workspace(model.train_inputs[0].shape[0], DTYPE)
        loss = lambda _: fast_nll(model, list(cfg.kernels), ws)  # noqa: E731
    elif cfg.engine == "gpytorch":
        loss = lambda _: gpytorch_loss(model)  # noqa: E731
    else:
        raise ValueError(f"estimator.engine must be 'fast' or 'gpytorch', got {cfg.engine!r}")
    return fit(model, loss, cfg.trainer, progress=progress, desc=desc)


def kernel_spec(model: MOGPRModel, kernels: list[str]) -> KernelSpec:
    """The trained kernel terms as plain values, for the posterior cache."""
    with torch.no_grad():
        return [(k, ls.detach(), float(s), None if a is None else float(a))
                for k, ls, s, a in kernel_hyperparameters(model, kernels)]


def posterior(model: MOGPRModel, cfg: GPConfig, basis_mean: bool = False) -> PosteriorCache:
    """The prediction cache of a trained model (rank ``cfg.cache_rank``). ``basis_mean``: the
    linear mean is re-estimated by generalised least squares under the trained kernel and
    written back into ``model.mean_module``."""
    X, Y = model.train_inputs[0], model.train_targets
    mean = model.mean_module
    with torch.no_grad():
        cache = PosteriorCache(X, Y, kernel_spec(model, list(cfg.kernels)),
                               noise_variances(model.likelihood).detach().clone(), mean.A, mean.c,
                               cfg.cache_rank, seed=cfg.trainer.seed, basis_mean=basis_mean)
        mean.A.copy_(cache.mean_A)
        mean.c.copy_(cache.mean_c)
    return cache


def model_state(model: MOGPRModel, cfg: GPConfig, prediction_settings: tuple[str, ...]) -> dict:
    """What a trained model is: its trained config fields, training data and gpytorch state."""
    trained = {k: v for k, v in vars(cfg).items() if k != "trainer" and k not in prediction_settings}
    return {"config": {k: (list(v) if k == "kernels" else v) for k, v in trained.items()},
            "X": model.train_inputs[0], "Y": model.train_targets, "model": model.state_dict()}


def restore_config(cfg: GPConfig, state: dict) -> None:
    """Set the trained config fields saved by ``model_state``."""
    for key, value in state["config"].items():
        setattr(cfg, key, value)
