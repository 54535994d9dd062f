"""Trajectories: the A-KIT reader, the mission simulator that writes the same layout, and
``resolve_root``/``load_split``, which turn a ``data`` config into train and test trajectories."""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from dvlprob.config import DataConfig
from dvlprob.data.akit import DataError, load_trajectory
from dvlprob.data.sim import simulate_missions
from dvlprob.data.trajectory import Trajectory

__all__ = ["DataError", "Trajectory", "load_split", "load_trajectory", "resolve_root"]


def resolve_root(cfg: DataConfig) -> Path:
    """The folder to read: ``data.root`` itself, or for the simulator the cache folder of
    ``data.sim`` under it (simulated on first use)."""
    if cfg.sim is not None:
        return simulate_missions(cfg.root, cfg.sim)
    root = Path(cfg.root)
    if not root.is_dir():
        raise DataError(f"data.root: {root} is not a folder (set data.root=PATH or DVLPROB_DATA, or use data=sim)")
    return root


def load_split(cfg: DataConfig, root: Path, progress: bool = False) -> tuple[list[Trajectory], list[Trajectory]]:
    """Load ``data.train`` and ``data.test`` trajectories from ``root``."""
    numbers = list(cfg.train) + list(cfg.test)
    loaded = {n: load_trajectory(root, n, cfg.imu_rate_hz, cfg.dvl_rate_hz)
              for n in tqdm(numbers, desc="load", disable=not progress)}
    return [loaded[n] for n in cfg.train], [loaded[n] for n in cfg.test]
