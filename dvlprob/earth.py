"""WGS-84 earth model in the local NED frame (Groves 2013, ch. 2), vectorised over ``(...)``.

Position is geodetic (latitude [rad], longitude [rad], altitude h [m]); underwater h < 0
(A-KIT's "Altitude" column), so depth = -h.
"""

from __future__ import annotations

import numpy as np

#: WGS-84 semi-major axis [m] (Groves 2013, eq. 2.73).
A = 6378137.0
#: WGS-84 flattening (Groves 2013, eq. 2.73).
FLATTENING = 1.0 / 298.257223563
#: First eccentricity squared.
E2 = FLATTENING * (2.0 - FLATTENING)
#: Earth rotation rate [rad/s] (Groves 2013, eq. 2.74).
OMEGA_IE = 7.292115e-5
#: WGS-84 earth gravitational constant [m^3/s^2] (Groves 2013, eq. 2.74).
MU = 3.986004418e14
#: Somigliana normal gravity at the equator [m/s^2] and its constant (Groves 2013, eq. 2.134).
G_EQUATOR = 9.7803253359
SOMIGLIANA_K = 0.001931853


def radii(lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Meridian R_N and transverse R_E radii of curvature [m] (Groves 2013, eqs. 2.105-2.106)."""
    s2 = np.sin(lat) ** 2
    d = 1.0 - E2 * s2
    return A * (1.0 - E2) / d**1.5, A / np.sqrt(d)


def gravity(lat: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Normal gravity magnitude [m/s^2] at latitude and altitude (Groves 2013, eqs. 2.134, 2.139)."""
    s2 = np.sin(lat) ** 2
    g0 = G_EQUATOR * (1.0 + SOMIGLIANA_K * s2) / np.sqrt(1.0 - E2 * s2)
    b = A * (1.0 - FLATTENING)
    m = OMEGA_IE**2 * A**2 * b / MU
    return g0 * (1.0 - 2.0 / A * (1.0 + FLATTENING + m - 2.0 * FLATTENING * s2) * h + 3.0 * h**2 / A**2)


def gravity_ned(lat: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Gravity vector in NED [m/s^2], along the ellipsoid normal (down). ``(..., 3)``."""
    g = gravity(lat, h)
    z = np.zeros_like(g)
    return np.stack([z, z, g], -1)


def earth_rate_ned(lat: np.ndarray) -> np.ndarray:
    """Earth rate ``w_ie^n`` [rad/s] (Groves 2013, eq. 2.123). ``(..., 3)``."""
    return OMEGA_IE * np.stack([np.cos(lat), np.zeros_like(lat), -np.sin(lat)], -1)


def transport_rate_ned(lat: np.ndarray, h: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
    """Transport rate ``w_en^n`` [rad/s] (Groves 2013, eq. 5.44). ``(..., 3)``."""
    RN, RE = radii(lat)
    vn, ve = v_ned[..., 0], v_ned[..., 1]
    return np.stack([ve / (RE + h), -vn / (RN + h), -ve * np.tan(lat) / (RE + h)], -1)


def position_rate(lat: np.ndarray, h: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
    """Time derivative of (lat, lon, h) from NED velocity (Groves 2013, eq. 5.45). ``(..., 3)``."""
    RN, RE = radii(lat)
    return np.stack(
        [v_ned[..., 0] / (RN + h), v_ned[..., 1] / ((RE + h) * np.cos(lat)), -v_ned[..., 2]], -1
    )


def ned_displacement(lat0: float, lon0: float, h0: float, lat, lon, h) -> np.ndarray:
    """Local north/east/down offsets [m] of positions from a reference (small-area approximation)."""
    RN, RE = radii(np.asarray(lat0))
    return np.stack(
        [(np.asarray(lat) - lat0) * (RN + h0), (np.asarray(lon) - lon0) * (RE + h0) * np.cos(lat0), -(np.asarray(h) - h0)],
        -1,
    )


def geodetic_offset(pos: np.ndarray, d_ned: np.ndarray) -> np.ndarray:
    """(lat, lon, h) change of a NED displacement d_ned (..., 3) [m] at pos (lat, lon, h) (..., 3)
    (Groves 2013, eq. 2.119: dlat = dN / (R_N + h), dlon = dE / ((R_E + h) cos lat), dh = -dD)."""
    RN, RE = radii(pos[..., 0])
    return np.stack([d_ned[..., 0] / (RN + pos[..., 2]), d_ned[..., 1] / ((RE + pos[..., 2]) * np.cos(pos[..., 0])),
                     -d_ned[..., 2]], -1)
