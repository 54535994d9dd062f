"""Typed containers for one trajectory: time in s, angles in rad, NED navigation frame."""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from dvlprob.config import VelocityTruth
from dvlprob.rotations import euler_to_dcm


@dataclass(frozen=True)
class IMUData:
    """100 Hz strapdown IMU; sample k is the mean over (t[k-1], t[k]]. Shapes (N,), (N, 3)."""

    t: np.ndarray
    acc: np.ndarray  # specific force f_ib^b [m/s^2]
    gyro: np.ndarray  # angular rate w_ib^b [rad/s]


@dataclass(frozen=True)
class GroundTruth:
    """Reference navigation solution at the DVL epochs. Shapes (M,), (M, 3)."""

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray  # altitude h [m], negative underwater
    v_ned: np.ndarray
    euler: np.ndarray  # roll, pitch, yaw [rad]

    @property
    def v_body(self) -> np.ndarray:
        """GT velocity in the body frame, ``C_n^b v^n``, (M, 3)."""
        return np.einsum("mji,mj->mi", euler_to_dcm(self.euler), self.v_ned)


@dataclass(frozen=True)
class DVLData:
    """Recorded DVL velocity in the body (DVL) frame. Shapes (M,), (M, 3)."""

    t: np.ndarray
    v: np.ndarray


@dataclass(frozen=True)
class Trajectory:
    number: int
    imu: IMUData
    gt: GroundTruth
    dvl: DVLData

    def velocity(self, truth: VelocityTruth) -> np.ndarray:
        """The velocity the beams are made from and the reference of per-ping scores
        (``data.truth``): GT in the body frame for ``gt``, else the recorded DVL velocity (``dvl``;
        ``smoothed``, which replaces it only as the training label). (M, 3) [m/s]."""
        return self.gt.v_body if VelocityTruth(truth) is VelocityTruth.gt else self.dvl.v
