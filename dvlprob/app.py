"""Hydra entry point: ``dvlprob ...`` or ``python -m dvlprob ...`` with Hydra overrides."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from dvlprob import experiment, tracking
from dvlprob.config import register_configs
from dvlprob.data import DataError

log = logging.getLogger("dvlprob")
CONF_DIR = str(Path(__file__).resolve().parent.parent / "conf")
#: Exit status for bad input (data or config values): distinct from Hydra's 1 for a crash.
EXIT_BAD_INPUT = 2

register_configs()


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def job(cfg: DictConfig) -> None:
    """One configuration. In a multirun a failing job is logged (its MLflow run is FAILED)
    and the sweep goes on; a single run exits with status 2 on bad input."""
    typed = OmegaConf.to_object(cfg)  # dataclass instances; schema errors surface before work
    if os.environ.get("CI"):
        typed.progress = False
    hc = HydraConfig.get()
    out_dir = Path(hc.runtime.output_dir)
    multirun = hc.mode == RunMode.MULTIRUN
    parent = Path(hc.sweep.dir) / tracking.PARENT_RUN_FILE if multirun else None
    try:
        metrics = experiment.run(typed, out_dir, OmegaConf.to_container(cfg, resolve=True),
                                 parent.read_text() if parent is not None and parent.is_file() else None)
    except Exception as e:
        if multirun:
            log.exception("job %s failed: %s", hc.job.num, e)
            return
        if isinstance(e, (DataError, ValueError)):
            log.error("%s", e)
            sys.exit(EXIT_BAD_INPUT)
        raise
    if metrics is None:
        print("already finished (MLflow), skipped")
        return
    print(experiment.rmse_table(metrics))
    print(f"metrics: {out_dir / 'metrics.json'}")


def main() -> None:
    """``dvlprob report [...]`` writes the sweep report; anything else is a Hydra job."""
    if len(sys.argv) > 1 and sys.argv[1] == "report":
        from dvlprob import report

        sys.exit(report.main(sys.argv[2:]))
    job()
