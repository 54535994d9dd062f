"""The ``data`` config as trajectories: the folder it names (the simulator's, simulated on first
use), its missions by name or number, the train and test split loaded, and each trajectory's span
without loading it. The data layer's readers below (``dvlprob.data``) take paths and numbers."""

from __future__ import annotations

import logging
from pathlib import Path

from tqdm import tqdm

from dvlprob.config import DataConfig
from dvlprob.core import DataError
from dvlprob.data import load_trajectory, logfolder as vehicle_log
from dvlprob.data.akit import DVL_COLUMNS, trajectory_files
from dvlprob.data.sim import simulate_missions
from dvlprob.data.trajectory import Trajectory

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
