"""The calibrated-LS oracle: least squares with the true beam error model removed.

It knows every error the beams were made with (``dvlprob.dvl.simulate_beams``): eq. (eqn:7)'s
bias b and scale factor s, and the scenario's per-beam scale errors k_i, true mounting C_rel
and speed-dependent noise std ``sigma_k = sigma + c |v_k|``. So it is the best any calibration
can do and the yardstick for learned sensor models. With the corrected beams
``z_i = (v_beam,i - b) / ((1 + s)(1 + k_i)) = b_i^T C_rel v + n_i sigma_k / ((1 + s)(1 + k_i))``,

    v = C_rel^T (T^T D T)^-1 T^T D z,   cov = sigma_k^2 / (1 + s)^2 C_rel^T (T^T D T)^-1 C_rel

with D = diag((1 + k_i)^2) over the received beams: weighted LS, the propagated covariance of
eq. (eqn:99) for the true noise (the honest R). Without scenario errors (k = 0, C_rel = I, c = 0)
it is LS on ``(v_beam - b) / (1 + s)``. sigma_k is the true noise model at the estimated speed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from dvlprob.dvl import BeamError, solvable_patterns
from dvlprob.estimators.base import Estimator


class OracleLS(Estimator):
    name = "oracle"

    def __init__(self, error: BeamError):
        """Told the beams' ``error`` (``dvlprob.dvl.BeamError``, the run's ``dvl`` group)."""
        self.T, self.bias, self.scale, self.noise_std = error.T, error.bias, error.scale, error.noise_std
        self.C_rel, self.beam_scale, self.noise_speed_coeff = error.C_rel, error.beam_scale, error.noise_speed_coeff

    @property
    def beam_matrix(self) -> np.ndarray:
        """The corrected beams' matrix against the configured DVL frame, ``T C_rel`` (4, 3)."""
        return self.T @ self.C_rel

    def fit(self, beams: np.ndarray, velocity: np.ndarray, context: Any = None) -> "OracleLS":
        return self  # it is told the error model, it learns nothing

    def corrected(self, beams: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The corrected beams z (M, 4), the weighted-LS velocity (M, 3) and its covariance per unit
        beam variance ``(A^T D A)^-1`` (M, 3, 3) with A = T C_rel, NaN on pings with fewer than 3
        beams."""
        beams = np.asarray(beams, dtype=float)
        z = (beams - self.bias) / ((1.0 + self.scale) * (1.0 + self.beam_scale))
        D = (1.0 + self.beam_scale) ** 2
        A = self.beam_matrix
        v = np.full((len(z), 3), np.nan)
        unit = np.full((len(z), 3, 3), np.nan)  # (A^T D A)^-1 per ping
        for pattern, rows in solvable_patterns(np.isfinite(z)):
            Ap, Dp = A[pattern], D[pattern]
            unit[rows] = np.linalg.inv(Ap.T @ (Dp[:, None] * Ap))
            v[rows] = np.einsum("mij,mj->mi", unit[rows], (z[rows][:, pattern] * Dp) @ Ap)
        return z, v, unit

    def beam_std(self, v: np.ndarray) -> np.ndarray:
        """sigma_k / (1 + s) per ping (M,): the true noise model at the speed v (M, 3); pings
        without a velocity take the median speed."""
        speed = np.linalg.norm(v, axis=1)
        speed = np.where(np.isfinite(speed), speed, np.nanmedian(speed) if np.isfinite(speed).any() else 0.0)
        return (self.noise_std + self.noise_speed_coeff * speed) / (1.0 + self.scale)

    def predict(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        _, v, unit = self.corrected(beams)
        return v, self.beam_std(v)[:, None, None] ** 2 * unit

    def predict_beams(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """The beams with the true error removed, z = ``T C_rel v + noise`` (``beam_matrix``), and
        their noise variances. ``(M, 4) -> (M, 4), (M, 4)``."""
        z, v, _ = self.corrected(beams)
        return z, (self.beam_std(v)[:, None] / (1.0 + self.beam_scale)) ** 2 * np.ones_like(z)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"T": torch.from_numpy(self.T), "bias": torch.tensor(self.bias), "scale": torch.tensor(self.scale),
                "noise_std": torch.tensor(self.noise_std), "C_rel": torch.from_numpy(self.C_rel),
                "beam_scale": torch.from_numpy(self.beam_scale),
                "noise_speed_coeff": torch.tensor(self.noise_speed_coeff)}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.T, self.C_rel, self.beam_scale = (state[k].numpy() for k in ("T", "C_rel", "beam_scale"))
        self.bias, self.scale, self.noise_std, self.noise_speed_coeff = (
            float(state[k]) for k in ("bias", "scale", "noise_std", "noise_speed_coeff"))
