"""MLflow tracking: one run per job; params are the flattened resolved config.

The default store is SQLite at ``runs/mlflow.db`` with artifacts under ``runs/mlartifacts``
(``tracking.uri`` / ``tracking.artifact_root``); ``make ui`` serves it on 127.0.0.1.
A Hydra multirun is one parent run (opened by ``SweepCallback``) with a child run per job;
each run carries the key of the config that produced it (``CONFIG_KEY_TAG``), so a rerun can
skip what already finished.
"""

from __future__ import annotations

import hashlib
import json
import logging
from contextlib import contextmanager
from enum import Enum
from pathlib import Path
from typing import Any, Iterator

import mlflow
from hydra.experimental.callback import Callback
from mlflow.entities import RunStatus
from omegaconf import DictConfig, OmegaConf

from dvlprob.config import TrackingConfig

log = logging.getLogger(__name__)
#: MLflow's limit on a parameter value's length (characters).
MAX_PARAM_LENGTH = 6000
CONFIG_KEY_TAG = "dvlprob.config_key"
PARENT_RUN_FILE = "mlflow_parent_run_id"


def flatten(tree: Any, prefix: str = "") -> dict[str, str]:
    """``{"a": {"b": 1}} -> {"a.b": "1"}``; lists are kept whole as JSON."""
    if isinstance(tree, dict):
        out: dict[str, str] = {}
        for key, value in tree.items():
            out.update(flatten(value, f"{prefix}{key}."))
        return out
    value = tree.value if isinstance(tree, Enum) else tree  # "propagated", not "LSCovariance.propagated"
    return {prefix[:-1]: (json.dumps(value) if isinstance(value, list) else str(value))[:MAX_PARAM_LENGTH]}


def config_key(params: dict[str, Any]) -> str:
    """Hash of a resolved config (as a plain dict): what identifies a result."""
    return hashlib.sha1(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()[:16]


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

    def set_tags(self, tags: dict[str, Any]) -> None:
        if self.active:
            mlflow.set_tags(tags)

    def log_artifact(self, path: Path | str, folder: str | None = None) -> None:
        if self.active:
            mlflow.log_artifact(str(path), artifact_path=folder)


def finished_run(cfg: TrackingConfig, key: str) -> str | None:
    """The id of a FINISHED run with this config key in the experiment, if there is one."""
    if not cfg.enabled:
        return None
    found = mlflow.search_runs(experiment_ids=[experiment_id(cfg)], output_format="list",
                               filter_string=f"tags.`{CONFIG_KEY_TAG}` = '{key}' and attributes.status = 'FINISHED'")
    return found[0].info.run_id if found else None


@contextmanager
def start_run(cfg: TrackingConfig, params: dict[str, Any], key: str, tags: dict[str, str] | None = None,
              parent_run_id: str | None = None) -> Iterator[Run]:
    """Open an MLflow run (status FAILED if the body raises), tagged with the config key and,
    in a sweep, its parent run, and log the flattened ``params``."""
    if not cfg.enabled:
        yield Run(active=False)
        return
    tags = {**(tags or {}), CONFIG_KEY_TAG: key}
    if parent_run_id:
        tags["mlflow.parentRunId"] = parent_run_id
    with mlflow.start_run(experiment_id=experiment_id(cfg), run_name=cfg.run_name, tags=tags) as run:
        mlflow.log_params(flatten(params))
        log.info("MLflow run %s in %s", run.info.run_id, cfg.uri)
        yield Run(active=True)


class SweepCallback(Callback):
    """Hydra callback: a multirun is one MLflow parent run; its id is left in the sweep folder
    for the jobs (which may run in other processes) to attach their child runs to."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        cfg = TrackingConfig(**OmegaConf.to_container(config.tracking, resolve=True))
        if not cfg.enabled:
            return
        sweep_dir = Path(config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        client = mlflow.MlflowClient(cfg.uri)
        run = client.create_run(experiment_id(cfg), run_name=f"sweep {sweep_dir.name}",
                                tags={"dvlprob.sweep_dir": str(sweep_dir.resolve())})
        (sweep_dir / PARENT_RUN_FILE).write_text(run.info.run_id)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        path = Path(config.hydra.sweep.dir) / PARENT_RUN_FILE
        if path.is_file():
            mlflow.MlflowClient(config.tracking.uri).set_terminated(path.read_text(), RunStatus.to_string(RunStatus.FINISHED))
