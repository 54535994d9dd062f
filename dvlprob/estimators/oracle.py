"""The calibrated-LS oracle: least squares with the true beam error model of eq. (eqn:7) removed.

It knows the bias b and scale factor s the beams were made with, so it is the best any
calibration can do and the yardstick for learned sensor models:

    v = (T^T T)^-1 T^T (v_beam - b) / (1 + s),    cov = sigma^2 (T^T T)^-1 / (1 + s)^2

(the propagated LS covariance of eq. (eqn:99) over the received beams, the honest R for white
beam noise sigma).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from dvlprob.config import DVLConfig
from dvlprob.dvl import janus_matrix, least_squares, ls_covariance
from dvlprob.estimators.base import Estimator


class CalibratedLS(Estimator):
    name = "oracle"

    def __init__(self, dvl: DVLConfig):
        self.T = janus_matrix(dvl.beam_pitch_deg)
        self.bias, self.scale = dvl.bias, dvl.scale_factor
        self.noise_variance = (dvl.noise_std / (1.0 + self.scale)) ** 2

    def fit(self, beams: np.ndarray, velocity: np.ndarray, context: Any = None) -> "CalibratedLS":
        return self  # it is told the error model, it learns nothing

    def predict(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        v = least_squares(np.asarray(beams, dtype=float) - self.bias, self.T).velocity / (1.0 + self.scale)
        return v, ls_covariance(beams, self.T, np.sqrt(self.noise_variance))

    def predict_beams(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """The beams with the true error removed, ``(v_beam - b) / (1 + s) = T v + n / (1 + s)``,
        and the noise variance. ``(M, 4) -> (M, 4), (M, 4)``."""
        beams = (np.asarray(beams, dtype=float) - self.bias) / (1.0 + self.scale)
        return beams, np.full(beams.shape, self.noise_variance)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"T": torch.from_numpy(self.T), "bias": torch.tensor(self.bias), "scale": torch.tensor(self.scale),
                "noise_variance": torch.tensor(self.noise_variance)}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.T = state["T"].numpy()
        self.bias, self.scale = float(state["bias"]), float(state["scale"])
        self.noise_variance = float(state["noise_variance"])
