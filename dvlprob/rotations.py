"""Rotation helpers, vectorised over leading dimensions (numpy, float64).

Conventions (those of the A-KIT data, PROVENANCE.md): NED navigation frame, body x forward,
y right, z down, Euler angles yaw-pitch-roll (Z-Y-X), ``C_b^n = Rz(yaw) Ry(pitch) Rx(roll)``.
"""

from __future__ import annotations

import numpy as np

#: Up to this rotation angle [rad] the Rodrigues coefficients are taken from their Taylor
#: series to the angle^4 term, whose remainder (angle^6 / 5040 < 2e-16 here) is below float64's
#: resolution, so no sin, cos or division is needed: every IMU step, navigation-frame rotation
#: and EKF attitude correction is far below it (A-KIT: 0.5 * 0.3 rad/s * 0.01 s = 1.5e-3 rad).
SERIES_MAX_ANGLE = 1e-2


#: ``skew(w) = w[SKEW_INDEX] * SKEW_SIGN``: which component of w, with which sign, fills each entry.
SKEW_INDEX = np.array([[0, 2, 1], [2, 0, 0], [1, 0, 0]])
SKEW_SIGN = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrix: ``skew(a) @ b == cross(a, b)``. ``(..., 3) -> (..., 3, 3)``."""
    return np.asarray(w, dtype=float)[..., SKEW_INDEX] * SKEW_SIGN


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis, broadcasting; cheaper than ``np.cross`` on small arrays."""
    return (skew(a) @ np.asarray(b, dtype=float)[..., None])[..., 0]


def euler_to_dcm(euler: np.ndarray) -> np.ndarray:
    """``C_b^n`` from (roll, pitch, yaw) [rad]. ``(..., 3) -> (..., 3, 3)``."""
    euler = np.asarray(euler, dtype=float)
    cr, cp, cy = np.cos(euler[..., 0]), np.cos(euler[..., 1]), np.cos(euler[..., 2])
    sr, sp, sy = np.sin(euler[..., 0]), np.sin(euler[..., 1]), np.sin(euler[..., 2])
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )


def dcm_to_euler(C: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) [rad] from ``C_b^n``; yaw in (-pi, pi]. ``(..., 3, 3) -> (..., 3)``."""
    C = np.asarray(C, dtype=float)
    roll = np.arctan2(C[..., 2, 1], C[..., 2, 2])
    pitch = -np.arcsin(np.clip(C[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(C[..., 1, 0], C[..., 0, 0])
    return np.stack([roll, pitch, yaw], -1)


def euler_rates_to_body_rate(euler: np.ndarray, euler_rate: np.ndarray) -> np.ndarray:
    """Body angular rate ``w_nb^b`` from Euler angles and their time derivatives. ``(..., 3)``."""
    r, p = euler[..., 0], euler[..., 1]
    dr, dp, dy = euler_rate[..., 0], euler_rate[..., 1], euler_rate[..., 2]
    return np.stack(
        [
            dr - dy * np.sin(p),
            dp * np.cos(r) + dy * np.sin(r) * np.cos(p),
            -dp * np.sin(r) + dy * np.cos(r) * np.cos(p),
        ],
        -1,
    )


def rodrigues_coefficients(angle2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``a = sin(t) / t`` and ``b = (1 - cos(t)) / t^2`` of squared angles t^2 (...): their Taylor
    series when every angle is below ``SERIES_MAX_ANGLE`` (exact to float64), else the functions
    (with the series where t is near zero)."""
    if angle2.max(initial=0.0) < SERIES_MAX_ANGLE**2:
        return 1.0 - angle2 * (1.0 / 6.0 - angle2 / 120.0), 0.5 - angle2 * (1.0 / 24.0 - angle2 / 720.0)
    angle = np.sqrt(angle2)
    small = angle < SERIES_MAX_ANGLE
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle2 * (1.0 / 6.0 - angle2 / 120.0), np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle2 * (1.0 / 24.0 - angle2 / 720.0), (1.0 - np.cos(safe)) / safe**2)
    return a, b


def rotvec_to_dcm(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``exp([phi x]) = I + a [phi x] + b (phi phi^T - |phi|^2 I)`` with
    ``a = sin|phi| / |phi|``, ``b = (1 - cos|phi|) / |phi|^2``. ``(..., 3) -> (..., 3, 3)``."""
    phi = np.asarray(phi, dtype=float)
    angle2 = np.einsum("...i,...i->...", phi, phi)
    a, b = rodrigues_coefficients(angle2)
    return (b[..., None, None] * (phi[..., :, None] * phi[..., None, :]) + a[..., None, None] * skew(phi)
            + (1.0 - b * angle2)[..., None, None] * np.eye(3))


def left_jacobian(theta: np.ndarray) -> np.ndarray:
    """SO(3)'s left Jacobian, ``Exp(theta + d) = Exp(J d) Exp(theta)`` to first order in d:
    ``J = I + b [theta x] + c [theta x]^2`` with b of ``rodrigues_coefficients`` and
    ``c = (t - sin t) / t^3`` (Sola, Deray & Atchuthan 2018, "A micro Lie theory for state
    estimation in robotics", sec. on SO(3)); c from its series, 1/6 - t^2/120 + t^4/5040, where
    t is below ``SERIES_MAX_ANGLE``. ``(..., 3) -> (..., 3, 3)``."""
    theta = np.asarray(theta, dtype=float)
    angle2 = np.einsum("...i,...i->...", theta, theta)
    a, b = rodrigues_coefficients(angle2)
    small = angle2 < SERIES_MAX_ANGLE**2
    c = np.where(small, 1.0 / 6.0 - angle2 * (1.0 / 120.0 - angle2 / 5040.0), (1.0 - a) / np.where(small, 1.0, angle2))
    K = skew(theta)
    return np.eye(3) + b[..., None, None] * K + c[..., None, None] * (K @ K)


def rotate(phi: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``exp([phi x]) x`` without forming the matrix (Rodrigues). ``(..., 3), (..., 3) -> (..., 3)``."""
    angle2 = np.einsum("...i,...i->...", phi, phi)[..., None]
    a, b = rodrigues_coefficients(angle2)
    return x * (1.0 - b * angle2) + a * cross(phi, x) + b * phi * np.einsum("...i,...i->...", phi, x)[..., None]


#: Below this sin(angle), ``log_so3`` returns the skew part itself: angle / sin(angle) - 1 is
#: angle^2 / 6 < 2e-25 there, far below float64's resolution.
LOG_SERIES_MAX_SIN = 1e-12


def log_so3(C: np.ndarray) -> np.ndarray:
    """Rotation vector of rotation matrices C (..., 3, 3) (angles below pi), the inverse of
    ``rotvec_to_dcm``. ``(..., 3, 3) -> (..., 3)``."""
    vee = 0.5 * np.stack([C[..., 2, 1] - C[..., 1, 2], C[..., 0, 2] - C[..., 2, 0], C[..., 1, 0] - C[..., 0, 1]], -1)
    s = np.linalg.norm(vee, axis=-1, keepdims=True)
    angle = np.arctan2(s, 0.5 * (np.trace(C, axis1=-2, axis2=-1)[..., None] - 1.0))
    big = s > LOG_SERIES_MAX_SIN
    return np.where(big, vee * angle / np.where(big, s, 1.0), vee)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles [rad] to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)

