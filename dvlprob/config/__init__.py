"""Structured configs (dataclasses) for the Hydra app, one module per conf group with its own
allowed values and check, so that every option is checked before any data is loaded:

    data.py  dvl.py  estimator.py  ekf.py  nav.py  imu.py  error_model.py  tracking.py   the groups (the
                  simulator's own schema, ``SimConfig``, is ``dvlprob.data.sim``'s)
    root.py       ``Config`` (one section per group), ``check`` (each group's), ``load``
    rules.py      the checks the groups share
    registry.py   the ConfigStore registration (the config package's only Hydra import)

The YAML files under ``conf/`` hold the values; these classes hold the schema and defaults.
"""

from dvlprob.config.data import PAPER_TEST, PAPER_TRAIN, DataConfig, LabelsConfig
from dvlprob.data.sim import IMUErrorConfig, SimConfig
from dvlprob.data.trajectory import VelocityTruth
from dvlprob.config.dvl import DVLConfig
from dvlprob.config.ekf import AIDS, DVL_STATES, EKFConfig
from dvlprob.config.error_model import ErrorModelConfig
from dvlprob.config.imu import IMUConfig
from dvlprob.config.nav import NavConfig
from dvlprob.config.estimator import (BeamsNetConfig, EstimatorConfig, GPConfig, LSConfig, LSCovariance, MOGPRConfig,
                                      MOGPRSensorConfig, TrainerConfig)
from dvlprob.config.root import Config, check, load
from dvlprob.config.tracking import TrackingConfig

__all__ = ["AIDS", "DVL_STATES", "PAPER_TEST", "PAPER_TRAIN", "BeamsNetConfig", "Config", "DVLConfig", "DataConfig",
           "EKFConfig", "ErrorModelConfig", "EstimatorConfig", "GPConfig", "IMUConfig", "IMUErrorConfig", "LSConfig",
           "LSCovariance", "LabelsConfig", "MOGPRConfig", "NavConfig", "MOGPRSensorConfig", "SimConfig",
           "TrackingConfig", "TrainerConfig", "VelocityTruth", "check", "load"]
