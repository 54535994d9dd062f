"""The structured configs in Hydra's ConfigStore: the root ``schema`` and each built-in
estimator's ``schema_<name>`` in the ``estimator`` group (the YAMLs list them in their
defaults, so that a typo or a wrong type is an error at composition). The package's only Hydra
import."""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig

from dvlprob.config.estimator import schema_name, schemas
from dvlprob.config.root import Config

#: The conf tree (one folder per group) that Hydra composes the config from.
CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def register() -> None:
    """Register the root schema and every built-in estimator schema."""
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
