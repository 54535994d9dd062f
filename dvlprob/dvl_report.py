"""The DVL's own report, without GT or an IMU: its beam geometry fitted from the velocity and
beams it reports, LS on its beams against its velocity, its beam noise and its covariance against
the one that noise implies. ``import-log`` fits the geometry of a DVL whose messages carry no unit
vectors; ``check-data`` reports the rest for every mission.

The geometry: the DVL's beams are ``beams = B v`` (eq. (eqn:4)), so each beam's row b_i is the
least-squares fit of its velocities to the reported velocities over the pings where both are valid.
The free fit gives b_i's norm (1 for a DVL whose velocity is its beams' LS); the unit vector is the
fit with |b_i| = 1 (tilt and azimuth), which the horizontal motion determines even where the
vertical velocity hardly varies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares as solve_least_squares

from dvlprob.dvl import N_BEAMS, least_squares

#: The median of |z| for z standard normal: a MAD over this is a std.
MAD_SCALE = 0.6744897501960817
#: Pings a beam's fit needs (3 unknowns, and some to spare).
MIN_FIT_PINGS = 10


@dataclass(frozen=True)
class BeamGeometry:
    """Fitted beam geometry: unit vectors T (4, 3) in the DVL frame as imported, the free fit's
    norms (4,), the RMS residual of each beam against ``T v`` [m/s] (4,) and its pings (4,)."""

    T: np.ndarray
    norm: np.ndarray
    residual_mps: np.ndarray
    pings: np.ndarray

    @property
    def tilt_deg(self) -> np.ndarray:
        """Each beam's angle from +z (the DVL's axis), (4,) [deg]."""
        return np.rad2deg(np.arccos(np.clip(self.T[:, 2], -1.0, 1.0)))

    @property
    def azimuth_deg(self) -> np.ndarray:
        """Each beam's ``atan2(y, x)``, (4,) [deg]."""
        return np.rad2deg(np.arctan2(self.T[:, 1], self.T[:, 0]))

    def as_json(self) -> dict[str, list[float]]:
        return {"tilt_deg": self.tilt_deg.tolist(), "azimuth_deg": self.azimuth_deg.tolist(), "norm": self.norm.tolist(),
                "residual_mps": self.residual_mps.tolist()}

    def table(self) -> str:
        rows = [f"{'beam':>4} {'tilt [deg]':>10} {'azimuth [deg]':>13} {'norm':>7} {'residual [m/s]':>14} {'pings':>6}"]
        rows += [f"{i + 1:>4} {self.tilt_deg[i]:10.2f} {self.azimuth_deg[i]:13.2f} {self.norm[i]:7.4f} "
                 f"{self.residual_mps[i]:14.4f} {self.pings[i]:>6}" for i in range(N_BEAMS)]
        return "\n".join(rows)


def unit(tilt: float, azimuth: float) -> np.ndarray:
    return np.array([np.cos(azimuth) * np.sin(tilt), np.sin(azimuth) * np.sin(tilt), np.cos(tilt)])


def fit_beam_geometry(v: np.ndarray, beams: np.ndarray) -> BeamGeometry | None:
    """The geometry of ``beams`` (N, 4) [m/s] against the reported velocity ``v`` (N, 3) [m/s]
    (NaN: invalid), the module's docstring; None where a beam has fewer than MIN_FIT_PINGS pings."""
    T, norm, residual, pings = np.zeros((N_BEAMS, 3)), np.zeros(N_BEAMS), np.zeros(N_BEAMS), np.zeros(N_BEAMS, int)
    for i in range(N_BEAMS):
        rows = np.isfinite(v).all(1) & np.isfinite(beams[:, i])
        pings[i] = int(rows.sum())
        if pings[i] < MIN_FIT_PINGS:
            return None
        V, y = v[rows], beams[rows, i]
        b = np.linalg.lstsq(V, y, rcond=None)[0]
        norm[i] = float(np.linalg.norm(b))
        start = np.array([np.arccos(np.clip(b[2] / norm[i], -1, 1)), np.arctan2(b[1], b[0])])
        angles = solve_least_squares(lambda a: V @ unit(*a) - y, start).x
        T[i] = unit(*angles)
        residual[i] = float(np.sqrt(np.mean((V @ T[i] - y) ** 2)))
    return BeamGeometry(T, norm, residual, pings)


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle between the rows of a and b, (4,) [deg]."""
    cos = np.sum(a * b, 1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.rad2deg(np.arccos(np.clip(cos, -1.0, 1.0)))


def beam_noise(beams: np.ndarray, T: np.ndarray) -> float:
    """The beams' noise std [m/s] from the LS residuals of the pings with all 4 beams: with 4 beams
    and 3 unknowns the residual r = (I - T T^+) n has one degree of freedom, ``|r|^2 ~ sigma^2
    chi^2_1``, so ``sigma = median |r| / MAD_SCALE`` (robust to outlying pings). NaN without such pings."""
    full = np.isfinite(beams).all(1)
    if not full.any():
        return float("nan")
    r = beams[full] - beams[full] @ (T @ np.linalg.pinv(T)).T
    return float(np.median(np.linalg.norm(r, axis=1)) / MAD_SCALE)


def dvl_report(v: np.ndarray, beams: np.ndarray | None, T: np.ndarray | None, cov: np.ndarray | None) -> dict:
    """A mission's DVL by itself: ``pings``, ``invalid_velocity``, ``invalid_beams`` (4), and with
    beams ``geometry`` (``fit_beam_geometry``), ``ls_vs_reported_mps`` ({rms, median} of |LS -
    reported| per axis, LS at T), ``beam_noise_mps``; with the DVL's own covariance (M, 3, 3)
    ``covariance``: its median std per axis against ``beam_noise_mps^2 (T^T T)^-1``'s."""
    out: dict = {"pings": int(len(v)), "invalid_velocity": int(np.count_nonzero(~np.isfinite(v).all(1)))}
    if beams is None:
        return out | {"invalid_beams": [0] * N_BEAMS}
    out["invalid_beams"] = np.count_nonzero(~np.isfinite(beams), 0).tolist()
    geometry = fit_beam_geometry(v, beams)
    if geometry is not None:
        out["geometry"] = geometry.as_json()
    if T is None:
        return out
    d = np.abs(least_squares(beams, T).velocity - v)
    out["ls_vs_reported_mps"] = {"rms": np.sqrt(np.nanmean(d**2, 0)).tolist(), "median": np.nanmedian(d, 0).tolist()}
    sigma = beam_noise(beams, T)
    out["beam_noise_mps"] = sigma
    if cov is not None and np.isfinite(cov).any():
        reported = np.sqrt(np.nanmedian(np.diagonal(cov, axis1=1, axis2=2), 0))
        implied = sigma * np.sqrt(np.diag(np.linalg.inv(T.T @ T)))
        out["covariance"] = {"reported_std_mps": reported.tolist(), "implied_std_mps": implied.tolist(),
                             "ratio": (reported / implied).tolist()}
    return out
