"""Hydra entry point: ``dvlprob ...`` or ``python -m dvlprob ...`` with Hydra overrides."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from dvlprob import experiment
from dvlprob.config import register_configs
from dvlprob.data import DataError

log = logging.getLogger("dvlprob")
CONF_DIR = str(Path(__file__).resolve().parent.parent / "conf")
#: Exit status for bad input (data or config values): distinct from Hydra's 1 for a crash.
EXIT_BAD_INPUT = 2

register_configs()


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def main(cfg: DictConfig) -> None:
    typed = OmegaConf.to_object(cfg)  # dataclass instances; schema errors surface before work
    if os.environ.get("CI"):
        typed.progress = False
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        metrics = experiment.run(typed, out_dir, OmegaConf.to_container(cfg, resolve=True))
    except (DataError, ValueError) as e:
        log.error("%s", e)
        sys.exit(EXIT_BAD_INPUT)
    print(experiment.rmse_table(metrics))
    print(f"metrics: {out_dir / 'metrics.json'}")
