"""Trajectories: the A-KIT reader, the mission simulator that writes the same layout, a vehicle's
own log folder (``dvlprob.data.logfolder``; a ``data.root`` with a ``vehicle.json``), and
``resolve_root``/``load_split``, which turn a ``data`` config into train and test trajectories."""

from __future__ import annotations

import logging
from pathlib import Path

from tqdm import tqdm

from dvlprob import memo
from dvlprob.config import DataConfig
from dvlprob.data import akit, logfolder as vehicle_log
from dvlprob.data.akit import DVL_COLUMNS, DataError, trajectory_files
from dvlprob.data.sim import simulate_missions
from dvlprob.data.trajectory import Trajectory
from dvlprob.files import content_digest

__all__ = ["DataError", "Trajectory", "data_files", "load_split", "load_trajectory", "resolve_missions", "resolve_root",
           "trajectory_spans"]
log = logging.getLogger(__name__)


def resolve_root(cfg: DataConfig) -> Path:
    """The folder to read: ``data.root`` itself, or for the simulator the cache folder of
    ``data.sim`` under it (simulated on first use)."""
    if cfg.sim is not None:
        return simulate_missions(cfg.root, cfg.sim)
    root = Path(cfg.root)
    if not root.is_dir():
        raise DataError(f"data.root: {root} is not a folder (set data.root=PATH or DVLPROB_DATA, or use data=sim)")
    return root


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


def resolve_missions(cfg: DataConfig) -> None:
    """``data.train`` and ``data.test`` as trajectory numbers, in place: a log folder's missions by
    name or number (``logfolder.mission_number``, a DataError naming the key for one it lacks);
    elsewhere a name is a DataError naming the key."""
    log_folder = cfg.sim is None and vehicle_log.is_log(Path(cfg.root))
    for key in ("train", "test"):
        given = list(getattr(cfg, key))
        if log_folder:
            setattr(cfg, key, [vehicle_log.mission_number(cfg.root, n, f"data.{key}") for n in given])
        elif not all(isinstance(n, int) for n in given):
            bad = next(n for n in given if not isinstance(n, int))
            raise DataError(f"data.{key}: {bad!r} is not a trajectory number ({cfg.root} names its trajectories by number)")


def load_split(cfg: DataConfig, root: Path, max_speed_mps: float | None = None, progress: bool = False
               ) -> tuple[list[Trajectory], list[Trajectory]]:
    """Load ``data.train`` and ``data.test`` trajectories from ``root``, each DVL sample faster than
    ``max_speed_mps`` a missing ping (logged with its stamp)."""
    numbers = list(cfg.train) + list(cfg.test)
    loaded = {n: load_trajectory(root, n, cfg.imu_rate_hz, cfg.dvl_rate_hz, max_speed_mps)
              for n in tqdm(numbers, desc="load", disable=not progress)}
    no_imu = [(key, t.label) for key in ("train", "test") for n in getattr(cfg, key) if (t := loaded[n]).imu is None]
    if no_imu:
        raise DataError("; ".join(f"data.{key}: mission {name} has no IMU stream (imu.parquet): a DVL-only log is "
                                  "checked (dvlprob check-data), not navigated" for key, name in no_imu))
    for n, t in loaded.items():
        if t.invalid_dvl:
            log.warning("trajectory %s: %d DVL sample(s) faster than dvl.max_speed_mps=%g are missing pings (at %s s)",
                        t.label, len(t.invalid_dvl), max_speed_mps, ", ".join(f"{x:.1f}" for x in t.invalid_dvl[:10]))
    return [loaded[n] for n in cfg.train], [loaded[n] for n in cfg.test]


def trajectory_spans(cfg: DataConfig) -> dict[int, tuple[float, float]]:
    """Each ``data.train`` and ``data.test`` trajectory's DVL span [s], without loading it: the
    simulator's ``[0, duration_s]``, or an A-KIT DVL file's first and last stamp (its first and
    last lines). A trajectory the data does not hold is a DataError naming the key."""
    numbers = {n: key for key in ("train", "test") for n in getattr(cfg, key)}
    if cfg.sim is not None:
        beyond = sorted(n for n in numbers if not 1 <= n <= cfg.sim.n_trajectories)
        if beyond:
            raise DataError(f"data.{numbers[beyond[0]]}: trajectory {beyond[0]} is not among the simulator's "
                            f"1-{cfg.sim.n_trajectories} (data.sim.n_trajectories)")
        return {n: (0.0, float(cfg.sim.duration_s)) for n in numbers}
    root, spans = resolve_root(cfg), {}
    if vehicle_log.is_log(root):
        return {n: vehicle_log.mission_span(root, vehicle_log.mission_number(root, n, f"data.{key}"))
                for n, key in numbers.items()}
    for n, key in numbers.items():
        path = trajectory_files(root, n)["DVL"]
        if not path.is_file():
            raise DataError(f"data.{key}: trajectory {n} is not in {root} ({path} not found)")
        with open(path) as f:
            lines = [line for line in f.read().splitlines()[1:] if line.strip()]
        try:
            spans[n] = (float(lines[0].split(",")[0]), float(lines[-1].split(",")[0]))
        except (IndexError, ValueError) as e:
            raise DataError(f"{path}: no readable {DVL_COLUMNS[0]!r} in its first and last lines ({e})") from e
    return spans
