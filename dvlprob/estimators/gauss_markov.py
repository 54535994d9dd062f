"""R for estimators whose errors are correlated in time: a first-order Gauss-Markov model per
axis (``dvlprob.calibration.ar1``), identified on held-out training trajectories, and the R that makes a
filter treat it right.

A first-order Gauss-Markov error sampled at the ping interval dt is AR(1),

    e_k = phi e_{k-1} + w_k,   phi = exp(-dt / tau),   var(e) = sigma^2             (1)

(Groves 2013, sec. 3.2.2). A Kalman filter that takes e as white with variance sigma^2 averages
N pings as if they held N independent errors; they hold about N (1 - phi) / (1 + phi)
(the AR(1) variance of a long mean, sigma^2 (1 + phi) / ((1 - phi) N)). So the equivalent
white noise over the filter's averaging horizon has variance

    sigma_eff^2 = sigma^2 (1 + phi) / (1 - phi)                                      (2)

and ``GaussMarkovR`` inflates the wrapped estimator's R_k per axis by that factor,
``R_k' = F^1/2 R_k F^1/2`` with ``F = diag((1 + phi) / (1 - phi))``. This is the inflation
alternative to augmenting the EKF with three error states; it keeps the filter at 12 states
and costs nothing per ping, and it is exact for the long-horizon average (what position
error integrates), conservative for single pings.

phi and sigma are identified from the errors of models trained without the trajectory they
are scored on (K folds over the training trajectories), pooled over trajectories, about zero:
a per-trajectory bias (the shrinkage of an inverse regression) is the extreme of correlation,
so it must count in phi, not be removed as a mean.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch

from dvlprob.calibration.ar1 import GaussMarkov, identify
from dvlprob.data.context import Context
from dvlprob.estimators.base import Estimator

def folds_of(trajectories: np.ndarray, k: int) -> list[np.ndarray]:
    """The distinct trajectory numbers split into k interleaved folds (1, 4, 7 / 2, 5, 8 / ...)."""
    numbers = np.unique(trajectories)
    if k < 2 or len(numbers) < k:
        raise ValueError(f"error_model.folds must be in [2, {len(numbers)}] (training trajectories), got {k}")
    return [numbers[i::k] for i in range(k)]


class GaussMarkovR(Estimator):
    """Wraps an estimator (built by ``factory``): the same velocity, R_k inflated by eq. (2) with
    phi identified by ``folds``-fold cross-validation over the training trajectories."""

    prediction_settings: tuple[str, ...] = ()

    def __init__(self, factory: Callable[[], Estimator], folds: int, dt: float):
        self.factory, self.folds, self.dt = factory, folds, dt
        self.base = factory()
        self.name = self.base.name
        self.prediction_settings = self.base.prediction_settings
        self.training_version = self.base.training_version
        self.model: GaussMarkov | None = None

    def fit(self, beams: np.ndarray, velocity: np.ndarray, context: Any = None) -> "GaussMarkovR":
        if not isinstance(context, Context):
            raise ValueError("error_model=gauss_markov needs the pings' context (trajectory numbers) to cross-validate")
        errors = []
        for held_out in folds_of(context.trajectory, self.folds):
            test = np.isin(context.trajectory, held_out)
            model = self.factory().fit(beams[~test], velocity[~test], context[~test])
            v_hat, _ = model.predict(beams[test], context[test])
            errors += [(v_hat - velocity[test])[context.trajectory[test] == n] for n in held_out]
        self.model = identify(errors, self.dt)
        self.base.fit(beams, velocity, context)
        return self

    def predict(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        v, R = self.base.predict(beams, context)
        f = np.sqrt(self.model.inflation)
        return v, R * f[None, :, None] * f[None, None, :]

    def describe(self) -> dict[str, Any]:
        return self.base.describe()

    def state_dict(self) -> dict[str, Any]:
        return {"base": self.base.state_dict(), "sigma": torch.as_tensor(self.model.sigma),
                "phi": torch.as_tensor(self.model.phi), "dt": self.dt}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.base.load_state_dict(state["base"])
        self.dt = state["dt"]
        self.model = GaussMarkov(state["sigma"].numpy(), state["phi"].numpy(), self.dt)
