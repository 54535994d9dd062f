"""The ``imu`` group: what the vehicle's IMU can measure, its full scale, beyond which a sample
is dropped at the navigator's door (``dvlprob.nav.checks``), and its check."""

from __future__ import annotations

from dataclasses import dataclass

from dvlprob.config.rules import at_least
from dvlprob.core import ACCEL_RANGE_G, GYRO_RANGE_DPS


@dataclass
class IMUConfig:
    """An IMU's full scale: the accelerometer's [g] and the gyro's [deg/s] (defaults: a
    navigation-grade IMU's, Honeywell HG9900's brochure)."""

    accel_range_g: float = ACCEL_RANGE_G
    gyro_range_dps: float = GYRO_RANGE_DPS


def check(imu: IMUConfig) -> None:
    """Positive ranges."""
    at_least("imu.accel_range_g", imu.accel_range_g, 0.0, strict=True)
    at_least("imu.gyro_range_dps", imu.gyro_range_dps, 0.0, strict=True)
