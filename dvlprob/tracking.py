"""MLflow tracking: one run per job; params are the flattened resolved config.

The default store is SQLite at ``runs/mlflow.db`` with artifacts under ``runs/mlartifacts``
(``tracking.uri`` / ``tracking.artifact_root``); ``make ui`` serves it on 127.0.0.1.
"""

from __future__ import annotations

import json
import logging
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import mlflow

from dvlprob.config import TrackingConfig

log = logging.getLogger(__name__)
#: MLflow's limit on a parameter value's length (characters).
MAX_PARAM_LENGTH = 6000


def flatten(tree: Any, prefix: str = "") -> dict[str, str]:
    """``{"a": {"b": 1}} -> {"a.b": "1"}``; lists are kept whole as JSON."""
    if isinstance(tree, dict):
        out: dict[str, str] = {}
        for key, value in tree.items():
            out.update(flatten(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: (json.dumps(tree) if isinstance(tree, list) else str(tree))[:MAX_PARAM_LENGTH]}


def experiment_id(cfg: TrackingConfig) -> str:
    """Point MLflow at the configured store and return the experiment's id, creating it with
    its artifacts under ``artifact_root`` when it is new."""
    mlflow.set_tracking_uri(cfg.uri)
    found = mlflow.get_experiment_by_name(cfg.experiment)
    if found is not None:
        return found.experiment_id
    root = Path(cfg.artifact_root).resolve()
    root.mkdir(parents=True, exist_ok=True)
    return mlflow.create_experiment(cfg.experiment, artifact_location=root.as_uri())


class Run:
    """The active run, or a no-op stand-in when tracking is off."""

    def __init__(self, active: bool):
        self.active = active

    def log_metrics(self, metrics: dict[str, float]) -> None:
        if self.active:
            mlflow.log_metrics(metrics)

    def log_artifact(self, path: Path | str, folder: str | None = None) -> None:
        if self.active:
            mlflow.log_artifact(str(path), artifact_path=folder)


@contextmanager
def start_run(cfg: TrackingConfig, params: dict[str, Any], tags: dict[str, str] | None = None) -> Iterator[Run]:
    """Open an MLflow run (status FAILED if the body raises) and log the flattened ``params``."""
    if not cfg.enabled:
        yield Run(active=False)
        return
    with mlflow.start_run(experiment_id=experiment_id(cfg), run_name=cfg.run_name, tags=tags) as run:
        mlflow.log_params(flatten(params))
        log.info("MLflow run %s in %s", run.info.run_id, cfg.uri)
        yield Run(active=True)
