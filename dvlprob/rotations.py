"""Rotation helpers, vectorised over leading dimensions (numpy, float64).

Conventions (those of the A-KIT data, PROVENANCE.md): NED navigation frame, body x forward,
y right, z down, Euler angles yaw-pitch-roll (Z-Y-X), ``C_b^n = Rz(yaw) Ry(pitch) Rx(roll)``.
"""

from __future__ import annotations

import numpy as np

#: Below this rotation angle [rad] the Rodrigues coefficients use their Taylor series.
SMALL_ANGLE = 1e-8


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrix: ``skew(a) @ b == cross(a, b)``. ``(..., 3) -> (..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -w[..., 2], w[..., 1]
    K[..., 1, 0], K[..., 1, 2] = w[..., 2], -w[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -w[..., 1], w[..., 0]
    return K


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis, broadcasting; cheaper than ``np.cross`` on small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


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


def rotvec_to_dcm(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``exp([phi x]) = I + a [phi x] + b (phi phi^T - |phi|^2 I)`` with
    ``a = sin|phi| / |phi|``, ``b = (1 - cos|phi|) / |phi|^2``. ``(..., 3) -> (..., 3, 3)``."""
    phi = np.asarray(phi, dtype=float)
    angle2 = np.einsum("...i,...i->...", phi, phi)
    angle = np.sqrt(angle2)
    small = angle < SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle2 / 6.0, np.sin(safe) / safe)[..., None, None]
    b = np.where(small, 0.5 - angle2 / 24.0, (1.0 - np.cos(safe)) / safe**2)[..., None, None]
    return (np.eye(3) * (1.0 - b * angle2[..., None, None]) + a * skew(phi)
            + b * (phi[..., :, None] * phi[..., None, :]))


def rotate(phi: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``exp([phi x]) x`` without forming the matrix (Rodrigues). ``(..., 3), (..., 3) -> (..., 3)``."""
    angle2 = np.einsum("...i,...i->...", phi, phi)[..., None]
    angle = np.sqrt(angle2)
    small = angle < SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return x * (1.0 - b * angle2) + a * cross(phi, x) + b * phi * np.einsum("...i,...i->...", phi, x)[..., None]


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles [rad] to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)

