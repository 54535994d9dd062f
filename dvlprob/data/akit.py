"""Reader for the upstream A-KIT layout: ``TrajectoryN/{DVL,GT,IMU}_trajectoryN.csv``.

Every file is checked (columns, values, NaNs, time order, sampling rate); each problem raises
one ``DataError`` naming the file and the line (1-based, the header is line 1).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import pandas as pd

from dvlprob.core import GAP_FACTOR, DataError
from dvlprob.data.trajectory import DVLData, GroundTruth, IMUData, Trajectory

IMU_COLUMNS = ["Time [s]", "ACC X [m/s^2]", "ACC Y [m/s^2]", "ACC Z [m/s^2]",
               "GYRO X [rad/s]", "GYRO Y [rad/s]", "GYRO Z [rad/s]"]
GT_COLUMNS = ["Time [s]", "Longitude [rad]", "Latitude [rad]", "Altitude [m]",
              "V North [m/s]", "V East [m/s]", "V Down [m/s]",
              "Roll [rad]", "Pitch [rad]", "Yaw [rad]"]
DVL_COLUMNS = ["Time [s]", "DVL X [m/s]", "DVL Y [m/s]", "DVL Z [m/s]"]
#: The DVL file's beam velocities, where its DVL recorded them (the simulator's with ``data.beams=recorded``).
BEAM_COLUMNS = [f"Beam {i} [m/s]" for i in range(1, 5)]
#: Accepted deviation of the median sampling interval from the nominal one.
RATE_TOLERANCE = 0.05
#: GT and DVL are logged with the same time vector; their timestamps may differ by at most this [s].
EPOCH_TOLERANCE_S = 1e-6
#: How far the IMU's span may fall short of GT's at either end, in GT sampling intervals: as a gap
#: (``GAP_FACTOR``). A-KIT's IMU files start and end up to 1.06 s off GT's by their clock fix.
SPAN_TOLERANCE_SAMPLES = GAP_FACTOR
HEADER_LINES = 1
#: The written tables' number format: 12 significant digits, below every sensor's resolution
#: (A-KIT's own files carry fewer).
CSV_FLOAT = "%.12g"


def trajectory_files(root: Path, n: int) -> dict[str, Path]:
    folder = Path(root) / f"Trajectory{n}"
    return {kind: folder / f"{kind}_trajectory{n}.csv" for kind in ("IMU", "GT", "DVL")}


def read_table(path: Path, columns: list[str], rate_hz: float) -> np.ndarray:
    """Read one CSV into a float array (rows, len(columns)) after checking it.

    Raises:
        DataError: missing file or column, non-numeric or missing value (truncated row), time
            not increasing, median sampling rate off by more than ``RATE_TOLERANCE``, or a gap.
    """
    if not path.is_file():
        raise DataError(f"{path}: file not found")
    try:
        df = pd.read_csv(path, skipinitialspace=True, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: cannot parse CSV: {e}") from e
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise DataError(f"{path}: missing column(s) {missing}; found {list(df.columns)}")
    if len(df) < 2:
        raise DataError(f"{path}: {len(df)} data rows, need at least 2")
    values = np.empty((len(df), len(columns)))
    for j, c in enumerate(columns):
        raw = df[c].str.strip()
        num = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(num))
        if bad.size:
            i = bad[0]
            cell = raw.iloc[i]
            what = ("missing value (truncated row?)" if pd.isna(cell) or cell == ""
                    else "NaN" if cell.lower() == "nan" else f"non-numeric value {cell!r}")
            raise DataError(f"{path}: line {i + 1 + HEADER_LINES}: {what} in column {c!r} ({bad.size} such rows)")
        values[:, j] = num
    check_times(path, values[:, 0], rate_hz, "line", HEADER_LINES + 1)
    return values


def check_times(path: Path, t: np.ndarray, rate_hz: float, row: str = "row", first: int = 0,
                gaps: bool = False) -> None:
    """A table's times t (N,) [s]: increasing, at ``rate_hz`` (the median interval within
    ``RATE_TOLERANCE``) and, unless ``gaps`` are allowed, without an interval longer than
    ``GAP_FACTOR`` nominal ones. A DataError names ``path`` and the ``row`` (numbered from ``first``)."""
    dt = np.diff(t)
    back = np.flatnonzero(dt <= 0)
    if back.size:
        i = back[0] + 1
        raise DataError(f"{path}: {row} {i + first}: time {t[i]} s does not increase (previous {t[i - 1]} s)")
    nominal = 1.0 / rate_hz
    median = float(np.median(dt))
    if abs(median - nominal) > RATE_TOLERANCE * nominal:
        raise DataError(f"{path}: median sampling interval {median:.4g} s, expected {nominal:.4g} s ({rate_hz} Hz)")
    long = np.flatnonzero(dt > GAP_FACTOR * nominal)
    if long.size and not gaps:
        i = long[0] + 1
        raise DataError(f"{path}: {row} {i + first}: gap of {dt[i - 1]:.4g} s before t = {t[i]} s "
                        f"({long.size} gaps longer than {GAP_FACTOR} sampling intervals)")


def impossible_missing(t: np.ndarray, v: np.ndarray, max_speed_mps: float | None) -> tuple[np.ndarray, tuple[float, ...]]:
    """DVL velocities v (M, 3) with each sample faster than ``max_speed_mps`` NaN (a missing ping),
    and those samples' stamps."""
    v = v.copy()
    invalid = np.linalg.norm(v, axis=1) > max_speed_mps if max_speed_mps is not None else np.zeros(len(v), dtype=bool)
    v[invalid] = np.nan
    return v, tuple(float(x) for x in t[invalid])


def has_beams(path: Path) -> bool:
    """Whether a DVL file's header names the beam columns."""
    if not path.is_file():
        return False
    with open(path) as f:
        return BEAM_COLUMNS[0] in f.readline()


def load_trajectory(root: Path | str, n: int, imu_rate_hz: float = 100.0, dvl_rate_hz: float = 1.0,
                    max_speed_mps: float | None = None) -> Trajectory:
    """Load and check trajectory ``n`` from an A-KIT root: GT and the DVL share their stamps, and
    the IMU covers GT's span to within ``SPAN_TOLERANCE_SAMPLES`` GT intervals (a shorter file is an
    error naming both spans). A DVL sample faster than ``max_speed_mps`` (a spike, or the DVL's
    own bad-velocity marker, -32.768 m/s for a Teledyne RDI) is a missing ping: NaN, its stamp in
    ``Trajectory.invalid_dvl``."""
    files = trajectory_files(Path(root), n)
    imu = read_table(files["IMU"], IMU_COLUMNS, imu_rate_hz)
    gt = read_table(files["GT"], GT_COLUMNS, dvl_rate_hz)
    dvl = read_table(files["DVL"], DVL_COLUMNS + (BEAM_COLUMNS if has_beams(files["DVL"]) else []), dvl_rate_hz)
    if gt.shape[0] != dvl.shape[0] or np.max(np.abs(gt[:, 0] - dvl[:, 0])) > EPOCH_TOLERANCE_S:
        raise DataError(f"{files['DVL']}: timestamps differ from {files['GT'].name} "
                        f"({dvl.shape[0]} vs {gt.shape[0]} rows); GT and DVL must share epochs")
    slack = SPAN_TOLERANCE_SAMPLES / dvl_rate_hz
    if imu[0, 0] - 1.0 / imu_rate_hz > gt[0, 0] + slack or imu[-1, 0] < gt[-1, 0] - slack:
        raise DataError(f"{files['IMU']}: spans {imu[0, 0]:.2f}-{imu[-1, 0]:.2f} s, short of {files['GT'].name}'s "
                        f"{gt[0, 0]:.2f}-{gt[-1, 0]:.2f} s (a truncated file?); the IMU must cover GT and the DVL")
    v, invalid = impossible_missing(dvl[:, 0], dvl[:, 1:4], max_speed_mps)
    return Trajectory(
        number=n,
        imu=IMUData(t=imu[:, 0], acc=imu[:, 1:4], gyro=imu[:, 4:7]),
        gt=GroundTruth(t=gt[:, 0], lon=gt[:, 1], lat=gt[:, 2], alt=gt[:, 3], v_ned=gt[:, 4:7], euler=gt[:, 7:10]),
        dvl=DVLData(t=dvl[:, 0], v=v, beams=dvl[:, 4:8] if dvl.shape[1] > 4 else None),
        invalid_dvl=invalid,
    )


def write_trajectory(root: Path, traj: Trajectory) -> None:
    """Write a trajectory in the A-KIT layout (what the simulator produces), with the DVL's beams
    as extra columns of its DVL file where it has them (``write_chunked`` of one chunk)."""
    write_chunked(root, traj.number, [traj.imu], lambda: (traj.gt, traj.dvl))


def write_chunked(root: Path, number: int, imu: Iterable[IMUData], gt_and_dvl: Callable[[], tuple[GroundTruth, DVLData]]
                  ) -> None:
    """Write trajectory ``number`` in the A-KIT layout as it is made: its IMU file a chunk of
    ``imu`` at a time (appended), then GT and the DVL from ``gt_and_dvl`` (called once the IMU is
    written)."""
    files = trajectory_files(root, number)
    files["IMU"].parent.mkdir(parents=True, exist_ok=True)
    for k, chunk in enumerate(imu):
        pd.DataFrame(np.column_stack([chunk.t, chunk.acc, chunk.gyro]), columns=IMU_COLUMNS).to_csv(
            files["IMU"], index=False, float_format=CSV_FLOAT, mode="w" if k == 0 else "a", header=k == 0)
    gt, dvl = gt_and_dvl()
    tables = {
        "GT": (GT_COLUMNS, np.column_stack([gt.t, gt.lon, gt.lat, gt.alt, gt.v_ned, gt.euler])),
        "DVL": (DVL_COLUMNS + (BEAM_COLUMNS if dvl.beams is not None else []),
                np.column_stack([dvl.t, dvl.v] + ([dvl.beams] if dvl.beams is not None else []))),
    }
    for kind, (columns, values) in tables.items():
        pd.DataFrame(values, columns=columns).to_csv(files[kind], index=False, float_format=CSV_FLOAT)