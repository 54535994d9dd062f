"""MOGPR estimator: beams (N, 4) -> velocity (N, 3) and covariance (N, 3, 3), numpy in and out.

Works on plain arrays from any DVL: only ``mean="ls"`` needs the beam geometry (pitch).
"""

from __future__ import annotations

from typing import Any

import logging

import numpy as np
import torch

from dvlprob.config.estimator import MOGPRConfig, build
from dvlprob.dvl import beam_matrix
from dvlprob.estimators.base import Estimator
from dvlprob.estimators.mogpr import gp
from dvlprob.estimators.mogpr.cache import Posterior
from dvlprob.estimators.mogpr.model import LinearMean, MOGPRModel
from dvlprob.estimators.training import History

log = logging.getLogger(__name__)
#: Velocity axes, the outputs.
N_OUTPUTS = 3
#: Standardisation and mean-function arrays saved with a model.
STATS = ("x_mean", "x_std", "y_mean", "y_std", "mean_A", "mean_c")
#: Initial hyperparameters per mean function (``gp.INIT``).
INIT_FOR_MEAN = {"zero": "near_linear", "ls": "residual"}


class MOGPR(Estimator):
    name, title = "mogpr", "MOGPR"
    #: Settings that only change ``predict``: not saved with a trained model, not in its cache key.
    prediction_settings = ("covariance", "cache_rank")

    def __init__(self, **options: Any):
        """``options``: the keys of ``MOGPRConfig`` (conf/estimator/mogpr.yaml; ``trainer`` as a
        dict or a ``TrainerConfig``), checked; the defaults are the paper's settings."""
        self.cfg = build(MOGPRConfig, options)
        self.cfg.check()
        self.name = self.cfg.name
        self.history: History | None = None
        self.cache: Posterior | None = None
        self.inference = "exact"  # resolved from cfg.inference by fit

    # -- standardisation and mean function ---------------------------------------------------
    def _standardize(self, beams: np.ndarray, velocity: np.ndarray) -> None:
        self.x_mean, self.x_std = beams.mean(0), beams.std(0)
        self.y_mean, self.y_std = velocity.mean(0), velocity.std(0)
        if (self.x_std == 0).any() or (self.y_std == 0).any():
            raise ValueError("MOGPR.fit: an input beam or output axis is constant in the training data")
        if self.cfg.mean == "zero":
            self.mean_A, self.mean_c = np.zeros((N_OUTPUTS, beams.shape[1])), np.zeros(N_OUTPUTS)
        else:  # ls: standardised LS, y_s = (pinv(T) (x_s * x_std + x_mean) - y_mean) / y_std
            Tp = np.linalg.pinv(beam_matrix(self.cfg.beam_pitch_deg, self.cfg.beam_unit_vectors))
            self.mean_A = (Tp * self.x_std[None, :]) / self.y_std[:, None]
            self.mean_c = (Tp @ self.x_mean - self.y_mean) / self.y_std

    def _x(self, beams: np.ndarray) -> np.ndarray:
        return (beams - self.x_mean) / self.x_std

    # -- model ---------------------------------------------------------------------------------
    def build_model(self, X: torch.Tensor, Y: torch.Tensor, inducing: torch.Tensor | None = None) -> MOGPRModel:
        """The gpytorch model with the documented initial hyperparameters (``gp.INIT``)."""
        mean = LinearMean(torch.as_tensor(self.mean_A, dtype=gp.DTYPE), torch.as_tensor(self.mean_c, dtype=gp.DTYPE))
        return gp.build_model(X, Y, mean, self.cfg, INIT_FOR_MEAN[self.cfg.mean], self.inference, inducing)

    # -- Estimator interface ----------------------------------------------------------------------
    def fit(self, beams: np.ndarray, velocity: np.ndarray, context: Any = None) -> "MOGPR":
        """Train the hyperparameters on (beams (N, 4), velocity (N, 3)) by Adam on the exact NLL
        or the sparse bound (``estimator.inference``)."""
        beams, velocity = beams[:: self.cfg.subsample], velocity[:: self.cfg.subsample]
        ok = np.isfinite(beams).all(1) & np.isfinite(velocity).all(1)
        beams, velocity = beams[ok], velocity[ok]
        self._standardize(beams, velocity)
        X = torch.as_tensor(self._x(beams), dtype=gp.DTYPE)
        Y = torch.as_tensor((velocity - self.y_mean) / self.y_std, dtype=gp.DTYPE)
        self.inference = gp.inference_for(self.cfg, len(X))
        log.info("mogpr: n = %d training pings -> %s inference (estimator.inference=%s)", len(X), self.inference,
                 self.cfg.inference)
        self.model = self.build_model(X, Y)
        self.history = gp.train(self.model, self.cfg, self.inference, progress=self.progress, desc="mogpr",
                                warm=self.warm)
        self.training = self.history.record()
        self.build_cache()
        return self

    def build_cache(self) -> None:
        self.cache = gp.posterior(self.model, self.cfg, self.inference)

    def predict(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Mean (M, 3) and diagonal covariance (M, 3, 3) [m/s, (m/s)^2]; NaN beams give NaN."""
        if self.cache is None:
            raise RuntimeError("MOGPR.predict before fit or load")
        beams = np.asarray(beams, dtype=float)
        ok = np.isfinite(beams).all(1)
        mean, var = np.full((len(beams), N_OUTPUTS), np.nan), np.full((len(beams), N_OUTPUTS), np.nan)
        if ok.any():
            m, v = self.cache.predict(self._x(beams[ok]), self.cfg.covariance == "predictive")
            mean[ok] = m * self.y_std + self.y_mean
            var[ok] = v * self.y_std**2
        cov = np.zeros((len(beams), N_OUTPUTS, N_OUTPUTS))
        idx = np.arange(N_OUTPUTS)
        cov[:, idx, idx] = var
        return mean, cov

    def describe(self) -> dict[str, Any]:
        return gp.describe(self.model, self.inference)

    def can_warm_start(self) -> bool:
        return gp.converges(self.cfg)

    def state_dict(self) -> dict[str, Any]:
        return {**gp.model_state(self.model, self.cfg, self.prediction_settings, self.inference, self.training),
                **{k: torch.as_tensor(getattr(self, k)) for k in STATS}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        gp.restore_config(self.cfg, state)
        self.training = state.get("training")
        self.inference = state["inference"]
        for k in STATS:
            setattr(self, k, state[k].numpy())
        self.model = self.build_model(state["X"], state["Y"], gp.saved_inducing(state))
        self.model.load_state_dict(state["model"])
        self.build_cache()

