"""The structured configs in Hydra's ConfigStore: the root ``schema`` and each built-in
estimator's ``schema_<name>`` in the ``estimator`` group (the YAMLs list them in their
defaults, so that a typo or a wrong type is an error at composition). The package's only Hydra
import."""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from typing import Any

from omegaconf import DictConfig, OmegaConf

from dvlprob.config.estimator import schema_name, schemas
from dvlprob.config.root import Config

#: The conf tree (one folder per group) that Hydra composes the config from.
CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def vehicle_value(root: str, key: str) -> Any:
    """``${vehicle:ROOT,KEY}``: the value of KEY in the log folder ROOT's ``vehicle.json``
    (``dvlprob.data.logfolder.read_vehicle``; conf/data/log.yaml), so that a run's DVL geometry and
    installation are the vehicle's, in its resolved config and its keys. Where ROOT is no log
    folder (Hydra resolves it while merging, before ``data.root`` is overridden) it is the
    schema's default: the reader then says what ROOT is not."""
    from dvlprob.config.dvl import DVLConfig
    from dvlprob.data.logfolder import is_log, read_vehicle

    return getattr(read_vehicle(root), key) if is_log(Path(root)) else getattr(DVLConfig(), key)


def register() -> None:
    """Register the root schema, every built-in estimator schema and the ``vehicle`` resolver."""
    OmegaConf.register_new_resolver("vehicle", vehicle_value, replace=True)
    cs = ConfigStore.instance()
    cs.store(name="schema", node=Config)
    for cls in schemas().values():
        cs.store(group="estimator", name=schema_name(cls), node=cls)


def composed(overrides: list[str]) -> DictConfig:
    """The config of ``conf/`` with Hydra overrides, composed outside a Hydra job (the commands,
    tests, benchmarks)."""
    register()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)
