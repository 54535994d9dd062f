"""What every layer may import: the error of unusable input data and the limits that several
layers share (a reader's gap check and the navigator's)."""

from __future__ import annotations

#: An interval longer than this many nominal intervals is a gap (A-KIT's files, a log's streams,
#: the filter's IMU).
GAP_FACTOR = 1.5


class DataError(ValueError):
    """A data file that cannot be used as it is; the message names the file and line."""
