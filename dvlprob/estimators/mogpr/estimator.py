"""MOGPR estimator: beams (N, 4) -> velocity (N, 3) and covariance (N, 3, 3), numpy in and out.

Works on plain arrays from any DVL: only ``mean="ls"`` needs the beam geometry (pitch).
"""

from __future__ import annotations

from typing import Any

import gpytorch
import numpy as np
import torch

from dvlprob.config import MOGPRConfig
from dvlprob.dvl import janus_matrix
from dvlprob.estimators.base import Estimator
from dvlprob.estimators.mogpr.cache import PosteriorCache
from dvlprob.estimators.mogpr.fast import ExactNLL, Workspace
from dvlprob.estimators.mogpr.model import (LinearMean, MOGPRModel, N_OUTPUTS, data_kernel, likelihood,
                                            noise_variances, scale_kernels)
from dvlprob.estimators.training import History, fit

DTYPE = torch.float64
#: Initial hyperparameters, in standardised units, as (lengthscale, outputscale / v) per kernel
#: and noise / v, where v is the mean variance of the residual targets (targets minus the mean
#: function). Chosen on A-KIT (trajectories 1-11, bias 0.011) so that 50 Adam steps (lr 0.1)
#: reach the loss of 300 steps; with gpytorch's defaults (noise 0.69) 50 steps leave the noise
#: near 0.7 and the model useless.
#: - zero mean: the GP itself carries the near-linear beam-to-velocity map, which takes long
#:   lengthscales and large signal variance (RBF, RQ); Matern 3/2 starts as the short-range
#:   term (it is given the long-range role when it is the only kernel).
#: - ls mean: the residual of LS is local and small: unit lengthscales, mostly noise.
INIT = {
    "zero": {"long": (12.0, 4.0), "short": (1.0, 0.01), "noise": 0.02},
    "ls": {"long": (1.0, 0.1), "short": (1.0, 0.1), "noise": 0.5},
}
INIT_RQ_ALPHA = 1.0  # the paper's RQ exponent


class MOGPR(Estimator):
    name = "mogpr"
    #: Settings that only change ``predict``: not saved with a trained model, not in its cache key.
    prediction_settings = ("covariance", "cache_rank")

    def __init__(self, cfg: MOGPRConfig | None = None, progress: bool = False):
        self.cfg = cfg or MOGPRConfig()
        self.progress = progress
        self.history: History | None = None
        self.cache: PosteriorCache | None = None

    # -- standardisation and mean function ---------------------------------------------------
    def _standardize(self, beams: np.ndarray, velocity: np.ndarray) -> None:
        self.x_mean, self.x_std = beams.mean(0), beams.std(0)
        self.y_mean, self.y_std = velocity.mean(0), velocity.std(0)
        if (self.x_std == 0).any() or (self.y_std == 0).any():
            raise ValueError("MOGPR.fit: an input beam or output axis is constant in the training data")
        if self.cfg.mean == "zero":
            self.mean_A, self.mean_c = np.zeros((N_OUTPUTS, beams.shape[1])), np.zeros(N_OUTPUTS)
        elif self.cfg.mean == "ls":
            # standardised LS: y_s = (pinv(T) (x_s * x_std + x_mean) - y_mean) / y_std
            Tp = np.linalg.pinv(janus_matrix(self.cfg.beam_pitch_deg))
            self.mean_A = (Tp * self.x_std[None, :]) / self.y_std[:, None]
            self.mean_c = (Tp @ self.x_mean - self.y_mean) / self.y_std
        else:
            raise ValueError(f"estimator.mean must be 'zero' or 'ls', got {self.cfg.mean!r}")

    def _x(self, beams: np.ndarray) -> torch.Tensor:
        return torch.as_tensor((beams - self.x_mean) / self.x_std, dtype=DTYPE)

    # -- model ---------------------------------------------------------------------------------
    def build_model(self, X: torch.Tensor, Y: torch.Tensor) -> MOGPRModel:
        """The gpytorch model with the documented initial hyperparameters."""
        mean = LinearMean(torch.as_tensor(self.mean_A, dtype=DTYPE), torch.as_tensor(self.mean_c, dtype=DTYPE))
        kernel = data_kernel(list(self.cfg.kernels), self.cfg.ard, X.shape[1], self.cfg.max_lengthscale)
        model = MOGPRModel(X, Y, likelihood(self.cfg.noise), kernel, mean).to(DTYPE)
        init = INIT[self.cfg.mean]
        with torch.no_grad():
            v = float((Y - mean(X)).var(0).mean())
            for name, term in zip(self.cfg.kernels, scale_kernels(model.kernel)):
                short = name == "matern32" and len(self.cfg.kernels) > 1
                lengthscale, scale = init["short" if short else "long"]
                if self.cfg.max_lengthscale is not None:  # start inside a bounded range
                    lengthscale = min(lengthscale, 0.5 * self.cfg.max_lengthscale)
                term.base_kernel.lengthscale = lengthscale
                term.outputscale = scale * v
                if name == "rq":
                    term.base_kernel.alpha = INIT_RQ_ALPHA
            lik = model.likelihood
            if lik.has_task_noise:  # split between the per-output and the global noise
                lik.task_noises = torch.full((N_OUTPUTS,), init["noise"] * v / 2, dtype=DTYPE)
                lik.noise = init["noise"] * v / 2
            else:
                lik.noise = init["noise"] * v
        return model

    def kernel_hyperparameters(self, model: MOGPRModel) -> list[tuple[str, torch.Tensor, torch.Tensor, torch.Tensor | None]]:
        """(kind, lengthscale (1, d), outputscale, alpha or None) per kernel term, differentiable."""
        out = []
        for name, term in zip(self.cfg.kernels, scale_kernels(model.kernel)):
            base = term.base_kernel
            out.append((name, base.lengthscale, term.outputscale, base.alpha if name == "rq" else None))
        return out

    def fast_nll(self, model: MOGPRModel) -> torch.Tensor:
        """gpytorch's training loss ``-mll = NLL / (n t)`` through the fast exact path."""
        X, Y = model.train_inputs[0], model.train_targets
        R = Y - model.mean_module(X)
        hyper: list[torch.Tensor] = []
        kinds = []
        for kind, ls, s, alpha in self.kernel_hyperparameters(model):
            kinds.append(kind)
            hyper += [ls, s] + ([alpha] if kind == "rq" else [])
        noise = noise_variances(model.likelihood)
        shared = not model.likelihood.has_task_noise
        if getattr(self, "workspace", None) is None or self.workspace.n != X.shape[0]:
            self.workspace = Workspace(X.shape[0], X.dtype)
        return ExactNLL.apply(X, R, noise, shared, tuple(kinds), self.workspace, *hyper) / Y.numel()

    @staticmethod
    def gpytorch_loss(model: MOGPRModel) -> torch.Tensor:
        """The reference loss: plain gpytorch, exact (Cholesky at any size)."""
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
        with gpytorch.settings.max_cholesky_size(10**7):
            return -mll(model(*model.train_inputs), model.train_targets)

    # -- Estimator interface ----------------------------------------------------------------------
    def fit(self, beams: np.ndarray, velocity: np.ndarray, context: Any = None) -> "MOGPR":
        """Train the hyperparameters on (beams (N, 4), velocity (N, 3)) by Adam on the exact NLL."""
        beams, velocity = beams[:: self.cfg.subsample], velocity[:: self.cfg.subsample]
        ok = np.isfinite(beams).all(1) & np.isfinite(velocity).all(1)
        beams, velocity = beams[ok], velocity[ok]
        self._standardize(beams, velocity)
        X = self._x(beams)
        Y = torch.as_tensor((velocity - self.y_mean) / self.y_std, dtype=DTYPE)
        self.model = self.build_model(X, Y)
        if self.cfg.engine == "fast":
            loss = lambda _: self.fast_nll(self.model)  # noqa: E731
        elif self.cfg.engine == "gpytorch":
            loss = lambda _: self.gpytorch_loss(self.model)  # noqa: E731
        else:
            raise ValueError(f"estimator.engine must be 'fast' or 'gpytorch', got {self.cfg.engine!r}")
        self.history = fit(self.model, loss, self.cfg.trainer, progress=self.progress, desc="mogpr")
        self.workspace = None  # free the n x n training buffers
        self.build_cache()
        return self

    def build_cache(self) -> None:
        X, Y = self.model.train_inputs[0], self.model.train_targets
        with torch.no_grad():
            spec = [(k, ls.detach(), float(s), None if a is None else float(a))
                    for k, ls, s, a in self.kernel_hyperparameters(self.model)]
            self.cache = PosteriorCache(X, Y - self.model.mean_module(X), spec,
                                        noise_variances(self.model.likelihood).detach().clone(),
                                        self.model.mean_module.A, self.model.mean_module.c,
                                        self.cfg.cache_rank, seed=self.cfg.trainer.seed)

    def predict(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Mean (M, 3) and diagonal covariance (M, 3, 3) [m/s, (m/s)^2]; NaN beams give NaN."""
        if self.cache is None:
            raise RuntimeError("MOGPR.predict before fit or load")
        if self.cfg.covariance not in ("latent", "predictive"):
            raise ValueError(f"estimator.covariance must be 'latent' or 'predictive', got {self.cfg.covariance!r}")
        beams = np.asarray(beams, dtype=float)
        ok = np.isfinite(beams).all(1)
        mean, var = np.full((len(beams), N_OUTPUTS), np.nan), np.full((len(beams), N_OUTPUTS), np.nan)
        if ok.any():
            with torch.no_grad():
                m, v = self.cache.predict(self._x(beams[ok]), self.cfg.covariance == "predictive")
            mean[ok] = m.numpy() * self.y_std + self.y_mean
            var[ok] = v.numpy() * self.y_std**2
        cov = np.zeros((len(beams), N_OUTPUTS, N_OUTPUTS))
        idx = np.arange(N_OUTPUTS)
        cov[:, idx, idx] = var
        return mean, cov

    def state_dict(self) -> dict[str, Any]:
        X, Y = self.model.train_inputs[0], self.model.train_targets
        stats = {k: torch.as_tensor(getattr(self, k)) for k in ("x_mean", "x_std", "y_mean", "y_std", "mean_A", "mean_c")}
        trained = {k: v for k, v in vars(self.cfg).items() if k != "trainer" and k not in self.prediction_settings}
        return {"config": {k: (list(v) if k == "kernels" else v) for k, v in trained.items()},
                "X": X, "Y": Y, "model": self.model.state_dict(), **stats}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for key, value in state["config"].items():
            setattr(self.cfg, key, value)
        for k in ("x_mean", "x_std", "y_mean", "y_std", "mean_A", "mean_c"):
            setattr(self, k, state[k].numpy())
        self.model = self.build_model(state["X"], state["Y"])
        self.model.load_state_dict(state["model"])
        self.build_cache()

