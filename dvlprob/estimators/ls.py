"""Least squares, eq. (eqn:99), with the constant measurement noise the paper gives LS."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from dvlprob.config.estimator import DVL_MANUFACTURER_STD, LSConfig, LSCovariance
from dvlprob.dvl import DEFAULT_BEAM_PITCH_DEG, beam_matrix, least_squares, ls_covariance
from dvlprob.estimators.base import Estimator


class LeastSquares(Estimator):
    """``v = (T^T T)^-1 T^T v_beam``. Covariance: ``r_std^2 I`` (``constant``: the manufacturer's
    0.02 m/s, paper Fig. mes_cov) or ``beam_noise_std^2 (T_p^T T_p)^-1`` over the beams T_p each
    ping received (``propagated``: the exact LS error covariance for white beam noise, eq.
    (eqn:99); beam bias is not in it). Pings with fewer than 3 valid beams get NaN velocity."""

    name, title, baseline = "ls", "LS", True

    def __init__(self, name: str = "ls", covariance: LSCovariance | str = LSCovariance.constant,
                 r_std: float = DVL_MANUFACTURER_STD, beam_noise_std: float = DVL_MANUFACTURER_STD,
                 beam_pitch_deg: float = DEFAULT_BEAM_PITCH_DEG, beam_unit_vectors: list | None = None):
        """The keys of ``LSConfig`` (conf/estimator/ls.yaml) and the DVL's beam geometry: its beam
        pitch [deg], or a recorded DVL's own beam unit vectors (4 x 3, ``dvl.beam_matrix``)."""
        LSConfig(name=name, covariance=covariance, r_std=r_std, beam_noise_std=beam_noise_std).check()
        self.name = name
        self.T = beam_matrix(beam_pitch_deg, beam_unit_vectors)
        self.propagated = LSCovariance(covariance) is LSCovariance.propagated
        self.R = beam_noise_std**2 * np.linalg.inv(self.T.T @ self.T) if self.propagated else r_std**2 * np.eye(3)
        self.beam_variance = beam_noise_std**2
        self.n_insufficient = 0

    def fit(self, beams: np.ndarray, velocity: np.ndarray, context: Any = None) -> "LeastSquares":
        return self  # LS has no parameters to learn: T is the known geometry

    def predict(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        solution = least_squares(beams, self.T)
        self.n_insufficient = solution.n_insufficient
        if self.propagated:
            return solution.velocity, ls_covariance(beams, self.T, np.sqrt(self.beam_variance))
        return solution.velocity, np.broadcast_to(self.R, (len(beams), 3, 3)).copy()

    def predict_beams(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Beam-level output for the tightly coupled update: the beams as they are (LS corrects
        nothing) with the beam noise variance ``beam_noise_std^2``. ``(M, 4) -> (M, 4), (M, 4)``."""
        beams = np.asarray(beams, dtype=float)
        return beams.copy(), np.full(beams.shape, self.beam_variance)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"T": torch.from_numpy(self.T), "R": torch.from_numpy(self.R),
                "beam_variance": torch.tensor(self.beam_variance), "propagated": torch.tensor(self.propagated)}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.T, self.R = state["T"].numpy(), state["R"].numpy()
        self.beam_variance, self.propagated = float(state["beam_variance"]), bool(state["propagated"])
