"""The ``tracking`` group: the MLflow store a job logs to (``dvlprob.tracking``), and its check."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from dvlprob.config.rules import at_least


@dataclass
class TrackingConfig:
    """MLflow tracking (``dvlprob.tracking``)."""

    #: Off: the run folder only, no MLflow run.
    enabled: bool = True
    #: MLflow tracking URI: a SQLite file, or a tracking server ``http://host:port``.
    uri: str = "sqlite:///runs/mlflow.db"
    #: Where a new experiment's artifacts go (a folder, for a file store).
    artifact_root: str = "runs/mlartifacts"
    #: MLflow experiment name (a sweep's experiment sets its own).
    experiment: str = "dvlprob"
    #: MLflow run name (null: the estimator and the job's overrides in a sweep, the estimator and
    #: its key settings in a single run).
    run_name: Optional[str] = None
    #: Seconds between a running job's heartbeats (its run's ``dvlprob.heartbeat`` tag).
    heartbeat_s: float = 30.0
    #: A RUNNING run whose heartbeat is older than this [s] (10 missed heartbeats), or whose
    #: process on this host is gone, was left by a killed job: the next job of its config marks
    #: it KILLED and computes it again.
    stale_after_s: float = 300.0


def check(tracking: TrackingConfig) -> None:
    """A heartbeat interval > 0 and a staleness limit beyond it."""
    at_least("tracking.heartbeat_s", tracking.heartbeat_s, 0.0, strict=True)
    at_least("tracking.stale_after_s", tracking.stale_after_s, tracking.heartbeat_s, strict=True)
