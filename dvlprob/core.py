"""What every layer may import: the error of unusable input data and the limits that several
layers share (a reader's gap check and the navigator's, the sensors' ranges)."""

from __future__ import annotations

#: An interval longer than this many nominal intervals is a gap (A-KIT's files, a log's streams,
#: the filter's IMU).
GAP_FACTOR = 1.5
#: A navigation-grade IMU's full scale: Honeywell HG9900's brochure (N61-1638-000-000), +-30 g
#: and +-800 deg/s (the ``imu`` group's defaults; the navigator's door, ``dvlprob.nav.checks``).
ACCEL_RANGE_G, GYRO_RANGE_DPS = 30.0, 800.0
#: A DVL's velocity range [m/s]: the Teledyne RDI Workhorse Navigator's +-10 m/s (Teledyne RDI
#: data sheet), ``dvl.max_speed_mps``'s default and the navigator's door's.
DVL_RANGE_MPS = 10.0


class DataError(ValueError):
    """A data file that cannot be used as it is; the message names the file and line."""
