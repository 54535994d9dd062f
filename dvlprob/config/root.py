"""The root config: one section per conf group, the run's seed and switches, and the check that
calls each group's own (``dvlprob.config.<group>.check``) before any data is loaded."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from omegaconf import MISSING, DictConfig, OmegaConf

from dvlprob.config import data, dvl, ekf, error_model, estimator, imu, nav, tracking
from dvlprob.config.data import DataConfig
from dvlprob.data.sim import SimBeamsConfig
from dvlprob.config.dvl import DVLConfig
from dvlprob.config.ekf import EKFConfig
from dvlprob.config.error_model import ErrorModelConfig
from dvlprob.config.imu import IMUConfig
from dvlprob.config.nav import NavConfig
from dvlprob.config.tracking import TrackingConfig


@dataclass
class Config:
    data: DataConfig = MISSING
    dvl: DVLConfig = field(default_factory=DVLConfig)
    #: The estimator's YAML keys (``_target_``, ``name`` and its options), as a dict: a built-in's
    #: are checked against its schema (``dvlprob.config.estimator``), a user's by its constructor.
    estimator: Any = MISSING
    error_model: ErrorModelConfig = field(default_factory=ErrorModelConfig)
    ekf: EKFConfig = field(default_factory=EKFConfig)
    nav: NavConfig = field(default_factory=NavConfig)
    imu: IMUConfig = field(default_factory=IMUConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    #: Seed of the beam noise and missing beams (a stream per trajectory) and of training.
    seed: int = 0
    #: Trained models are cached here by the config that produced them (null: no cache).
    cache_dir: Optional[str] = "runs/cache"
    #: Print progress bars (tqdm); off when the CI environment variable is set.
    progress: bool = True
    #: Write the per-run PNGs (EKF errors, R trace) beside their CSVs; off for large sweeps,
    #: whose report draws its own figures from the CSVs.
    figures: bool = True


def check(cfg: Config, test_set: bool = True) -> None:
    """Every group's options (a ValueError naming the key), before any data is loaded or model
    trained; ``data.test`` only where it is used (``test_set``; ``calibrate`` fits ``data.train``)."""
    data.check(cfg.data, test_set)
    dvl.check(cfg.dvl)
    estimator.check(cfg.estimator)
    error_model.check(cfg.error_model, list(cfg.data.train))
    ekf.check(cfg.ekf)
    nav.check(cfg.nav)
    imu.check(cfg.imu)
    tracking.check(cfg.tracking)
    if cfg.dvl.true_time_offset_s and cfg.data.sim is None:
        raise ValueError("dvl.true_time_offset_s simulates a DVL clock offset: a simulator setting (data=sim); "
                         "a recorded DVL has its own (data.dvl_time_offsets)")


def load(node: DictConfig) -> Config:
    """The typed config of a composed one: each group's dataclass, and the estimator's keys as a
    plain dict (resolved), whatever its schema; with ``data.beams=recorded`` on the simulator,
    the beams its DVL records (``SimConfig.beams``, from ``dvl``)."""
    cfg = OmegaConf.to_object(node)
    if cfg.data.sim is not None and cfg.data.beams == "recorded":  # the simulated DVL records eq. (7)'s beams
        d = cfg.dvl
        cfg.data.sim.beams = SimBeamsConfig(d.bias, d.scale_factor, d.noise_std, d.beam_pitch_deg, d.beam_unit_vectors)
    cfg.estimator = OmegaConf.to_container(node.estimator, resolve=True)
    return cfg
