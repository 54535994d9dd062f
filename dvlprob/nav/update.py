"""The measurement update's arithmetic, eqs. (gain), (postriori): the R the filter uses (its
floor) and the Joseph-form update of P (``dvlprob.nav.ekf.INSDVLFilter.update``)."""

from __future__ import annotations

import numpy as np

#: Relative asymmetry above which a measurement covariance R is rejected, and the relative size
#: of a negative eigenvalue that makes it indefinite (rejected) rather than round-off (floored).
SYMMETRY_TOLERANCE = 1e-9


def floored_covariance(R: np.ndarray, floor_std: float) -> tuple[np.ndarray | None, bool]:
    """A measurement covariance R (k, k) as the filter uses it, and whether it was floored: None
    for one that is not finite, not symmetric or indefinite (an eigenvalue below
    ``-SYMMETRY_TOLERANCE`` of the largest: an estimator's error, the measurement is rejected);
    a positive semi-definite R with an eigenvalue below ``floor_std**2`` (a zero R, a singular
    one: a noise no sensor has, with which every update would be refused or the filter trust the
    measurement exactly) with those eigenvalues raised to it, ``V max(lambda, floor) V^T``; else R
    itself."""
    scale = np.abs(R).max() if R.size else 0.0
    if not np.isfinite(R).all() or np.abs(R - R.T).max() > SYMMETRY_TOLERANCE * scale:
        return None, False
    lam, V = np.linalg.eigh(R)
    if lam.min() >= floor_std**2:
        return R, False
    if lam.min() < -SYMMETRY_TOLERANCE * max(scale, floor_std**2):
        return None, False
    return (V * np.maximum(lam, floor_std**2)) @ V.T, True


def joseph_update(P: np.ndarray, H: np.ndarray, R: np.ndarray, dz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (gain), (postriori): ``K = P H^T S^-1``, ``dx = K dz``, P in Joseph form
    ``(I - K H) P (I - K H)^T + K R K^T``. Returns the new P (symmetrised) and dx."""
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T
    I_KH = np.eye(len(P)) - K @ H
    P = I_KH @ P @ I_KH.T + K @ R @ K.T
    return 0.5 * (P + P.T), K @ dz
