"""Error metrics."""

from __future__ import annotations

import numpy as np
import pandas as pd

from dvlprob.data.trajectory import GroundTruth
from dvlprob.earth import ned_displacement
from dvlprob.rotations import euler_to_dcm, wrap_angle

AXES = ("x", "y", "z")
#: Keys of the navigation RMSE, in the order of the paper's Tables res12/res13.
NAV_KEYS = ("v_north", "v_east", "v_down", "roll_deg", "pitch_deg", "yaw_deg")


def scored(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The pings (N,) a per-ping score counts: a finite estimate and a finite reference (a DVL
    sample the loader found impossible has none)."""
    return np.isfinite(estimate).all(axis=1) & np.isfinite(reference).all(axis=1)


def velocity_rmse(estimate: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """Per-axis RMSE and the RMSE of the error norm, ``sqrt(mean ||v_hat - v||^2)`` [m/s],
    over pings with a finite estimate and reference (all NaN when there is none, e.g. two beams
    throughout). ``(N, 3), (N, 3) -> {"x", "y", "z", "norm"}``."""
    ok = scored(estimate, reference)
    if not ok.any():
        return {a: float("nan") for a in (*AXES, "norm")}
    err = estimate[ok] - reference[ok]
    out = {a: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, a in enumerate(AXES)}
    out["norm"] = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    return out


def coverage_2sigma(estimate: np.ndarray, reference: np.ndarray, cov: np.ndarray) -> dict[str, float]:
    """Per axis, the fraction of pings whose error lies within 2 sigma of the estimator's own
    covariance (a calibrated Gaussian gives 0.954). ``(N, 3), (N, 3), (N, 3, 3)``."""
    ok = scored(estimate, reference)
    if not ok.any():
        return {a: float("nan") for a in AXES}
    err = np.abs(estimate[ok] - reference[ok])
    sd = np.sqrt(np.diagonal(cov[ok], axis1=1, axis2=2))
    return {a: float(np.mean(err[:, i] <= 2.0 * sd[:, i])) for i, a in enumerate(AXES)}


#: Thirds of a trajectory's speed range for ``coverage_by_speed``.
SPEED_THIRDS = ("low", "middle", "high")


def coverage_by_speed(estimate: np.ndarray, reference: np.ndarray, cov: np.ndarray) -> dict[str, dict[str, float]]:
    """``coverage_2sigma`` in each third (low, middle, high) of the reference speed range
    [min |v|, max |v|], split in equal widths: where the noise grows with the speed, a constant R
    over-covers the slow third and under-covers the fast one. ``(N, 3), (N, 3), (N, 3, 3)``."""
    speed = np.linalg.norm(reference, axis=1)
    edges = np.linspace(np.nanmin(speed), np.nanmax(speed), len(SPEED_THIRDS) + 1)
    third = np.clip(np.searchsorted(edges, speed, side="right") - 1, 0, len(SPEED_THIRDS) - 1)
    return {name: coverage_2sigma(estimate[third == k], reference[third == k], cov[third == k])
            for k, name in enumerate(SPEED_THIRDS)}


def navigation_rmse(v_ned: np.ndarray, euler: np.ndarray, v_ref: np.ndarray, euler_ref: np.ndarray) -> dict[str, float]:
    """RMSE of NED velocity [m/s] and of roll, pitch, yaw [deg] (differences wrapped to
    (-180, 180]) as in the paper's Tables res12/res13. All inputs (E, 3)."""
    dv = np.sqrt(np.mean((v_ned - v_ref) ** 2, axis=0))
    de = np.rad2deg(np.sqrt(np.mean(wrap_angle(euler - euler_ref) ** 2, axis=0)))
    return dict(zip(NAV_KEYS, map(float, np.concatenate([dv, de]))))


def attitude_error(C_hat: np.ndarray, C: np.ndarray) -> np.ndarray:
    """psi with ``C_hat = (I + [psi x]) C`` (the EKF's convention), from the skew part of
    ``C_hat C^T``. ``(E, 3, 3) x 2 -> (E, 3)`` [rad]."""
    M = C_hat @ np.swapaxes(C, -1, -2)
    return 0.5 * np.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], -1)


def nees(err: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared ``e^T P^-1 e`` per epoch. ``(E, n), (E, n, n) -> (E,)``."""
    return np.einsum("ei,ei->e", err, np.linalg.solve(P, err[..., None])[..., 0])


def horizontal_error_final(lat, lon, lat_ref, lon_ref, alt_ref) -> tuple[float, float]:
    """Final horizontal position error [m] and that error as % of the reference's horizontal
    distance travelled."""
    ned = ned_displacement(lat_ref[0], lon_ref[0], alt_ref[0], lat_ref, lon_ref, alt_ref)
    est = ned_displacement(lat_ref[0], lon_ref[0], alt_ref[0], lat[-1], lon[-1], alt_ref[-1])
    error = float(np.hypot(*(est[:2] - ned[-1, :2])))
    distance = float(np.sum(np.hypot(*np.diff(ned[:, :2], axis=0).T)))
    return error, 100.0 * error / distance


def horizontal_error_rmse(lat, lon, lat_ref, lon_ref, alt_ref) -> float:
    """Horizontal position RMSE [m] over the epochs, ``sqrt(mean(dN^2 + dE^2))``: unlike the
    final error, not one noisy sample. All inputs (E,)."""
    ref = ned_displacement(lat_ref[0], lon_ref[0], alt_ref[0], lat_ref, lon_ref, alt_ref)
    est = ned_displacement(lat_ref[0], lon_ref[0], alt_ref[0], lat, lon, alt_ref)
    return float(np.sqrt(np.mean(np.sum((est[:, :2] - ref[:, :2]) ** 2, axis=1))))


#: Window of the centred moving average that separates the error a filter cannot average out
#: (issue 8's navigation-grade metrics) [s].
LOWFREQ_WINDOW_S = 30.0


def velocity_error_stats(estimate: np.ndarray, reference: np.ndarray, t: np.ndarray) -> dict[str, dict[str, float]]:
    """What of a velocity error a navigation filter keeps, per axis ``{x, y, z}``:

    - ``mean``: the error's mean [m/s] (a bias the filter cannot average away);
    - ``lowfreq_rmse``: RMS of its centred ``LOWFREQ_WINDOW_S`` moving average (full windows
      of finite errors only) [m/s];
    - ``acf1``: its lag-1 autocorrelation about the mean (0 for white noise).

    ``estimate``, ``reference`` (N, 3) at times t (N,), in time order."""
    err = pd.DataFrame(np.asarray(estimate) - np.asarray(reference), columns=list(AXES))
    window = max(1, int(round(LOWFREQ_WINDOW_S / np.median(np.diff(t)))))
    lowfreq = err.rolling(window, center=True, min_periods=window).mean()
    centred = err - err.mean()
    acf1 = (centred * centred.shift(1)).mean() / (centred**2).mean()
    return {"mean": {a: float(err[a].mean()) for a in AXES},
            "lowfreq_rmse": {a: float(np.sqrt((lowfreq[a] ** 2).mean())) for a in AXES},
            "acf1": {a: float(acf1[a]) for a in AXES}}


def dead_reckoning_error_final(v_body: np.ndarray, gt: GroundTruth) -> float:
    """Final horizontal error [m] of DVL-only dead reckoning: the body-frame velocity (E, 3) at
    the GT epochs, rotated with the GT attitude and integrated (trapezoidal rule) from the GT
    start. A ping without a velocity (NaN) repeats the last one (zero before the first)."""
    v = pd.DataFrame(v_body).ffill().fillna(0.0).to_numpy()
    v_ned = np.einsum("eij,ej->ei", euler_to_dcm(gt.euler), v)
    ned = ned_displacement(gt.lat[0], gt.lon[0], gt.alt[0], gt.lat, gt.lon, gt.alt)
    track = np.sum(0.5 * (v_ned[1:] + v_ned[:-1]) * np.diff(gt.t)[:, None], axis=0)
    return float(np.hypot(*(track[:2] - ned[-1, :2])))
