"""First-order Gauss-Markov (AR(1)) errors: their identification from error sequences and the
effective-sample factor that makes an average of correlated errors as uncertain as it is.

Sampled at interval dt, ``e_k = phi e_{k-1} + w_k``, ``phi = exp(-dt / tau)``, ``var(e) = sigma^2``
(Groves 2013, sec. 3.2.2); a mean of N such errors holds about N (1 - phi) / (1 + phi)
independent ones, so its variance is inflated by ``(1 + phi) / (1 - phi)`` over the white-noise
value. Used by ``dvlprob.estimators.gauss_markov`` (the filter's R) and ``dvlprob.calibration.calibrate``
(standard errors of a fit to correlated residuals).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AXES = 3
#: phi is kept below this so that the inflation (1 + phi) / (1 - phi) stays finite (<= 2e4).
MAX_PHI = 0.9999


@dataclass
class GaussMarkov:
    """Per-axis first-order Gauss-Markov error: sigma (3,) [m/s], phi (3,) at interval dt [s]."""

    sigma: np.ndarray
    phi: np.ndarray
    dt: float

    @property
    def tau(self) -> np.ndarray:
        """Correlation time [s], ``-dt / ln(phi)`` (0 where phi <= 0)."""
        with np.errstate(divide="ignore"):
            return np.where(self.phi > 0, -self.dt / np.log(np.clip(self.phi, 1e-300, MAX_PHI)), 0.0)

    @property
    def inflation(self) -> np.ndarray:
        """The effective-sample factor ``(1 + phi) / (1 - phi)`` per axis, >= 1 (white or
        anti-correlated: 1)."""
        phi = np.clip(self.phi, 0.0, MAX_PHI)
        return (1.0 + phi) / (1.0 - phi)


def identify(errors: list[np.ndarray], dt: float) -> GaussMarkov:
    """Fit the AR(1) model per axis to error sequences (each (N_i, 3), in time order, one per
    trajectory): ``phi = sum e_k e_{k-1} / sum e_{k-1}^2`` over consecutive finite pairs within
    each sequence, ``sigma^2 = mean e^2``; both about zero, pooled."""
    var, count = np.zeros(AXES), 0
    num, den = np.zeros(AXES), np.zeros(AXES)
    for e in errors:
        e = np.asarray(e, dtype=float)
        ok = np.isfinite(e).all(1)
        var += np.sum(e[ok] ** 2, axis=0)
        count += int(ok.sum())
        pair = ok[1:] & ok[:-1]
        num += np.sum(e[1:][pair] * e[:-1][pair], axis=0)
        den += np.sum(e[:-1][pair] ** 2, axis=0)
    if count < 2 or (den == 0).any():
        raise ValueError("Gauss-Markov identification needs at least two consecutive finite errors per axis")
    return GaussMarkov(sigma=np.sqrt(var / count), phi=num / den, dt=dt)
