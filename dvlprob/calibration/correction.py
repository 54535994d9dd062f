"""A measured DVL velocity's systematic error against the velocity it should read, fitted on pairs
from trajectories with a reference (a calibration run), and its inverse: what a navigation engineer
applies as fixed corrections after calibrating the installation.

Two models of the measured velocity v against the true one u (both in the DVL's configured frame):

- ``mounting``, eq. (1) of ``dvlprob.calibration.calibrate`` without the lever arm (which the run's installation
  carries): ``v = (1 + s) C u`` with ``C = exp(-[delta x]) ~ I - [delta x]``, fitted to first order
  as ``v - u = s u + [u x] delta``; 4 parameters, the classical DVL calibration of scale factor and
  misalignment;
- ``linear``: ``v = M u + c`` with any 3x3 M and offset c (12 parameters), which also takes a
  constant offset (A-KIT's DVL reads about -0.002 m/s vertically) and cross-axis terms.

Both are fitted by least squares with the outliers left out as ``dvlprob.calibration.calibrate`` leaves them
(``within``), their standard errors from the normal matrix with the residuals' AR(1)
effective-sample factor (``dvlprob.calibration.ar1``). ``correct`` inverts the fitted model exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dvlprob.calibration.ar1 import identify
from dvlprob.calibration.calibrate import MAX_ITERATIONS, within
from dvlprob.config.estimator import CORRECTIONS
from dvlprob.rotations import rotvec_to_dcm, skew

#: The parameters of each model, in the order of its design matrix.
PARAMETERS = {"mounting": ("scale", "mount_roll_deg", "mount_pitch_deg", "mount_yaw_deg"),
              "linear": tuple(f"dM_{i}{j}" for i in "xyz" for j in "xyz") + ("c_x", "c_y", "c_z")}
#: What Exail's Delph INS declares a good DVL calibration, as issue 26 quotes it: scale factor SD
#: below 0.1% and heading (yaw misalignment) SD below 0.1 deg.
GOOD_SCALE_SD = 0.001
GOOD_HEADING_SD_DEG = 0.1


@dataclass(frozen=True)
class VelocityCorrection:
    """A fitted model ``v = M u + c`` of the measured velocity v against the true u (module
    docstring): M (3, 3), c (3,), its parameters with their standard errors in reported units
    (``PARAMETERS[kind]``: s and delta in deg, or the entries of M - I and c), and how many of
    the pairs were left out as outliers."""

    kind: str
    M: np.ndarray
    c: np.ndarray
    parameters: dict[str, dict[str, float]]
    rejected: int

    def correct(self, v: np.ndarray) -> np.ndarray:
        """The true velocity under the model, ``u = M^-1 (v - c)``. ``(N, 3) -> (N, 3)``."""
        return (np.asarray(v, dtype=float) - self.c) @ np.linalg.inv(self.M).T

    @property
    def good(self) -> bool | None:
        """Whether a ``mounting`` fit meets the Delph INS criterion (``GOOD_SCALE_SD``,
        ``GOOD_HEADING_SD_DEG``); None for ``linear``, which has no heading of its own."""
        if self.kind != "mounting":
            return None
        return (self.parameters["scale"]["std"] < GOOD_SCALE_SD
                and self.parameters["mount_yaw_deg"]["std"] < GOOD_HEADING_SD_DEG)

    def as_json(self) -> dict[str, object]:
        return {"kind": self.kind, "parameters": self.parameters, "rejected": self.rejected,
                **({"good": self.good} if self.good is not None else {})}


def design(u: np.ndarray, kind: str) -> np.ndarray:
    """The design matrix of ``v - u = A theta`` per pair, ``(N, 3) -> (N, 3, P)``."""
    if kind == "mounting":
        return np.concatenate([u[:, :, None], skew(u)], axis=2)
    A = np.zeros((len(u), 3, 12))
    for i in range(3):
        A[:, i, 3 * i:3 * i + 3] = u
        A[:, i, 9 + i] = 1.0
    return A


def fit_correction(measured: list[np.ndarray], truth: list[np.ndarray], kind: str) -> VelocityCorrection:
    """The ``kind`` model (``CORRECTIONS``) fitted to pairs of measured and true velocities, each a
    list of (N_i, 3) arrays in time order (one per trajectory, for the residuals' correlation);
    pairs with a non-finite value are skipped, outliers rejected until the kept set repeats."""
    if kind not in CORRECTIONS:
        raise ValueError(f"correction must be one of {', '.join(CORRECTIONS)}; got {kind!r}")
    finite = [np.isfinite(v).all(1) & np.isfinite(u).all(1) for v, u in zip(measured, truth)]
    v = np.concatenate([x[ok] for x, ok in zip(measured, finite)])
    u = np.concatenate([x[ok] for x, ok in zip(truth, finite)])
    if len(v) < len(PARAMETERS[kind]):
        raise ValueError(f"a {kind} correction needs at least {len(PARAMETERS[kind])} pairs with a reference, got {len(v)}")
    A, y = design(u, kind), v - u
    keep = np.ones(len(v), dtype=bool)
    for _ in range(MAX_ITERATIONS):
        theta, *_ = np.linalg.lstsq(A[keep].reshape(-1, A.shape[2]), y[keep].reshape(-1), rcond=None)
        new = within(y - A @ theta)
        if (new == keep).all():
            break
        keep = new
    r = (y - A @ theta)[keep]
    sizes = np.cumsum([0] + [int(ok.sum()) for ok in finite])
    series = [np.where(keep[a:b, None], (y - A @ theta)[a:b], np.nan) for a, b in zip(sizes, sizes[1:])]
    inflation = float(np.mean(identify(series, 1.0).inflation))  # the factor does not depend on dt
    J = A[keep].reshape(-1, A.shape[2])
    sigma2 = float(r.reshape(-1) @ r.reshape(-1) / (J.shape[0] - J.shape[1]))
    se = np.sqrt(np.diag(sigma2 * inflation * np.linalg.inv(J.T @ J)))
    if kind == "mounting":
        M, c, unit = (1.0 + theta[0]) * rotvec_to_dcm(-theta[1:]), np.zeros(3), np.r_[1.0, np.full(3, np.rad2deg(1.0))]
    else:
        M, c, unit = np.eye(3) + theta[:9].reshape(3, 3), theta[9:], np.ones(12)
    parameters = {p: {"value": float(x), "std": float(e)} for p, x, e in zip(PARAMETERS[kind], theta * unit, se * unit)}
    return VelocityCorrection(kind, M, c, parameters, int((~keep).sum()))
