"""LS with the DVL's installation calibrated on training trajectories with a reference: the
classical answer to a DVL's own systematic error (what a navigation engineer does after a
calibration run), beside which every learned model of it is judged."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from dvlprob.config.estimator import DVL_MANUFACTURER_STD, CalibratedLSConfig, LSCovariance
from dvlprob.calibration.correction import PARAMETERS, VelocityCorrection, fit_correction
from dvlprob.dvl import DEFAULT_BEAM_PITCH_DEG, least_squares
from dvlprob.estimators.ls import LeastSquares


class CalibratedLeastSquares(LeastSquares):
    """LS, eq. (eqn:99), then the fitted correction of ``dvlprob.calibration.correction`` applied as a fixed
    one: ``u = M^-1 (v_LS - c)`` with covariance ``M^-1 R M^-T`` (R of LS, ``covariance``). ``fit``
    fits ``v_LS = M u + c`` on the training pairs (beams, reference velocity at the DVL in its
    configured frame: GT labels, ``data.labels.source=gt``): ``correction=mounting`` the scale factor
    and misalignment (4 parameters), ``linear`` a 3x3 matrix and an offset (12). Its beam-level
    output for the tightly coupled update is the beams less ``T c`` against the beam matrix ``T M``."""

    name, title, baseline = "ls_calibrated", "LS calibrated", True

    def __init__(self, name: str = "ls_calibrated", covariance: LSCovariance | str = LSCovariance.propagated,
                 r_std: float = DVL_MANUFACTURER_STD, beam_noise_std: float = DVL_MANUFACTURER_STD,
                 correction: str = "mounting", beam_pitch_deg: float = DEFAULT_BEAM_PITCH_DEG,
                 beam_unit_vectors: list | None = None):
        """The keys of ``CalibratedLSConfig`` (conf/estimator/ls_calibrated.yaml) and the DVL's beam
        geometry (``LeastSquares``)."""
        CalibratedLSConfig(name=name, covariance=covariance, r_std=r_std, beam_noise_std=beam_noise_std,
                           correction=correction).check()
        super().__init__(name, covariance, r_std, beam_noise_std, beam_pitch_deg, beam_unit_vectors)
        self.kind = correction
        self.M, self.c = np.eye(3), np.zeros(3)
        self.correction: VelocityCorrection | None = None

    def fit(self, beams: np.ndarray, velocity: np.ndarray, context: Any = None) -> "CalibratedLeastSquares":
        """The correction from LS on the training beams (N, 4) against their reference velocity (N, 3)."""
        self.correction = fit_correction([least_squares(beams, self.T).velocity], [np.asarray(velocity, float)], self.kind)
        self.M, self.c = self.correction.M, self.correction.c
        return self

    def predict(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        v, cov = super().predict(beams, context)
        M_inv = np.linalg.inv(self.M)
        return (v - self.c) @ M_inv.T, M_inv @ cov @ M_inv.T

    @property
    def beam_matrix(self) -> np.ndarray:
        """The corrected beams' matrix against the configured DVL frame, ``T M`` (4, 3)."""
        return self.T @ self.M

    def predict_beams(self, beams: np.ndarray, context: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """The beams less the offset's share ``T c``, against ``beam_matrix``, with the beam noise
        variance. ``(M, 4) -> (M, 4), (M, 4)``."""
        corrected, variance = super().predict_beams(beams, context)
        return corrected - self.T @ self.c, variance

    def describe(self) -> dict[str, Any]:
        """The fitted correction: its parameters with their standard errors, the outliers left out
        and, for ``mounting``, whether it meets the Delph INS criterion."""
        return self.correction.as_json() if self.correction is not None else {"kind": self.kind}

    def state_dict(self) -> dict[str, torch.Tensor]:
        p = self.correction.parameters if self.correction is not None else {}
        return {**super().state_dict(), "M": torch.from_numpy(self.M), "c": torch.from_numpy(self.c),
                "parameters": torch.tensor([[p[k]["value"], p[k]["std"]] for k in PARAMETERS[self.kind]] if p else [],
                                           dtype=torch.float64),
                "rejected": torch.tensor(self.correction.rejected if self.correction is not None else 0)}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        super().load_state_dict(state)
        self.M, self.c = state["M"].numpy(), state["c"].numpy()
        values = state["parameters"].tolist()
        self.correction = VelocityCorrection(
            self.kind, self.M, self.c, {k: {"value": x, "std": e} for k, (x, e) in zip(PARAMETERS[self.kind], values)},
            int(state["rejected"])) if values else None
