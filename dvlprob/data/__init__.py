"""Trajectories: the A-KIT reader, the mission simulator that writes the same layout, a vehicle's
own log folder (``dvlprob.data.logfolder``; a ``data.root`` with a ``vehicle.json``), read by
number. The ``data`` config becomes trajectories in ``dvlprob.datasets``."""

from __future__ import annotations

import logging
from pathlib import Path

from dvlprob import memo
from dvlprob.data import akit, logfolder as vehicle_log
from dvlprob.data.akit import trajectory_files
from dvlprob.core import DataError
from dvlprob.data.trajectory import Trajectory
from dvlprob.files import content_digest

__all__ = ["DataError", "Trajectory", "data_files", "load_trajectory"]
log = logging.getLogger(__name__)


#: Bytes of trajectories a process keeps (``load_trajectory``): an A-KIT trajectory is ~5 MB, so
#: all 13, which every job of an A-KIT sweep reads, are kept.
REMEMBERED_BYTES = 256 * 2**20
trajectories = memo.Remembered(REMEMBERED_BYTES)


def load_trajectory(root: Path | str, n: int, imu_rate_hz: float = 100.0, dvl_rate_hz: float = 1.0,
                    max_speed_mps: float | None = None) -> Trajectory:
    """Trajectory ``n`` of ``root``: a log folder's mission (its rates from ``vehicle.json``) or
    A-KIT's (``akit.load_trajectory``, at the given rates). Read once per process while its files'
    contents are the same (``dvlprob.memo``; the files are hashed, 3 ms for an A-KIT trajectory
    against 0.3-0.5 s to parse them)."""
    files = [f for f in data_files(Path(root), n) if f.is_file()]  # a missing one is the reader's error to name
    inputs = (str(Path(root).resolve()), n, imu_rate_hz, dvl_rate_hz, max_speed_mps, [str(f) for f in files],
              content_digest(files))
    return trajectories.get(inputs, lambda: read_trajectory(root, n, imu_rate_hz, dvl_rate_hz, max_speed_mps))


def read_trajectory(root: Path | str, n: int, imu_rate_hz: float = 100.0, dvl_rate_hz: float = 1.0,
                    max_speed_mps: float | None = None) -> Trajectory:
    """What ``load_trajectory`` reads, every time."""
    if vehicle_log.is_log(Path(root)):
        return vehicle_log.load_mission(root, n, max_speed_mps)
    return akit.load_trajectory(root, n, imu_rate_hz, dvl_rate_hz, max_speed_mps)


def data_files(root: Path, n: int) -> list[Path]:
    """The files trajectory ``n`` of ``root`` is read from (its content, ``run.store.data_key``)."""
    if vehicle_log.is_log(root):
        return vehicle_log.mission_files(root, n)
    return list(trajectory_files(root, n).values())


