"""Least squares, eq. (eqn:99), with the constant measurement noise the paper gives LS."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from dvlprob.config import DVL_MANUFACTURER_STD
from dvlprob.dvl import DEFAULT_BEAM_PITCH_DEG, janus_matrix, least_squares
from dvlprob.estimators.base import Estimator


class LeastSquares(Estimator):
    """``v = (T^T T)^-1 T^T v_beam``; covariance ``r_std^2 I`` (the manufacturer's 0.02 m/s,
    paper Fig. mes_cov). Pings with fewer than 3 valid beams get NaN velocity."""

    name = "ls"

    def __init__(self, beam_pitch_deg: float = DEFAULT_BEAM_PITCH_DEG, r_std: float = DVL_MANUFACTURER_STD):
        self.T = janus_matrix(beam_pitch_deg)
        self.r_std = float(r_std)
        self.n_insufficient = 0

    def fit(self, beams: np.ndarray, velocity: np.ndarray, context: Any = None) -> "LeastSquares":
        return self  # LS has no parameters to learn: T is the known geometry

    def predict(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        solution = least_squares(beams, self.T)
        self.n_insufficient = solution.n_insufficient
        cov = np.broadcast_to(self.r_std**2 * np.eye(3), (len(beams), 3, 3)).copy()
        return solution.velocity, cov

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"T": torch.from_numpy(self.T), "r_std": torch.tensor(self.r_std, dtype=torch.float64)}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.T = state["T"].numpy()
        self.r_std = float(state["r_std"])
