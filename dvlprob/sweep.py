"""A Hydra multirun as one MLflow parent run with a child run per job (``SweepCallback``, named
in ``conf/config.yaml``), the files that tell a sweep's jobs their parent and their labels, and the
reaping of parents left RUNNING by a sweep process that died."""

from __future__ import annotations

import json
import logging
import os
import shutil
import socket
import time
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from mlflow import MlflowClient
from mlflow.entities import RunStatus
from omegaconf import DictConfig, OmegaConf

from dvlprob.config import TrackingConfig
from dvlprob.tracking import (HEARTBEAT_TAG, HOST_TAG, PID_TAG, SWEEP_DIR_TAG, client, experiment_id,
                              gone_on_this_host, retrying)

log = logging.getLogger(__name__)
#: In the sweep folder: the parent run's id, for the jobs (which may run in other processes) to
#: attach their child runs to; the sweep's varying keys (command-line sweeps and the experiment's
#: sweeper params), for the jobs' run names.
PARENT_RUN_FILE = "mlflow_parent_run_id"
SWEEP_KEYS_FILE = "sweep_keys.json"
#: A failed job's record in the sweep folder (``failed/<job number>.json``), and the parent run's
#: tag that lists them (MLflow keeps tag values up to 5000 characters).
FAILED_FOLDER, FAILED_TAG, MAX_TAG_LENGTH = "failed", "dvlprob.failed_jobs", 5000


def record_failure(sweep_dir: Path, job: int, label: str, error: Exception) -> None:
    """A failed job's number, label (its values of the sweep's keys) and error, for the sweep's
    end (``SweepCallback.on_multirun_end``); the job may run in another process."""
    folder = sweep_dir / FAILED_FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{job}.json").write_text(json.dumps({"job": job, "label": label, "error": f"{type(error).__name__}: {error}"}))


def failures(sweep_dir: Path) -> list[dict[str, Any]]:
    """The failed jobs of a sweep, by job number."""
    folder = sweep_dir / FAILED_FOLDER
    found = [json.loads(p.read_text()) for p in folder.glob("*.json")] if folder.is_dir() else []
    return sorted(found, key=lambda f: f["job"])


def reap_stale_sweeps(c: MlflowClient, cfg: TrackingConfig, experiment: str, sweep_dir: str) -> None:
    """Mark KILLED the parent runs of this sweep folder left RUNNING by a sweep process that
    died (its jobs' runs are reaped by the jobs themselves, ``Tracker.reap_stale``). A parent has
    no heartbeat thread, so only its host and pid tell."""
    found = retrying(cfg.uri, c.search_runs, [experiment], filter_string="attributes.status = 'RUNNING'")
    for run in found:
        tags = run.data.tags
        if tags.get(SWEEP_DIR_TAG) == sweep_dir and gone_on_this_host(tags):
            retrying(cfg.uri, c.set_terminated, run.info.run_id, RunStatus.to_string(RunStatus.KILLED))
            log.warning("MLflow parent run %s of %s was left RUNNING by a sweep that died: marked KILLED",
                        run.info.run_id, sweep_dir)


def sweep_keys(config: DictConfig) -> list[str]:
    """The keys a multirun varies: its command-line sweeps (``dvl.bias=0.001,0.011``) and the
    sweeper's params (an experiment config's ``hydra.sweeper.params``)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(list(config.hydra.overrides.task))
    keys = [o.key_or_group for o in parsed if o.is_sweep_override()]
    params = config.hydra.sweeper.get("params") or {}
    return keys + [k for k in params if k not in keys]


def job_label(keys: list[str], overrides: list[str]) -> str:
    """The job's values of the sweep's varying keys, ``"dvl.bias=0.001 estimator=ls"``."""
    values = dict(o.split("=", 1) for o in overrides if "=" in o)
    return " ".join(f"{k}={values[k]}" for k in keys if k in values)


class SweepCallback(Callback):
    """Hydra callback: a multirun is one MLflow parent run; its id is left in the sweep folder
    for the jobs (which may run in other processes) to attach their child runs to. The store is
    opened, migrated and the experiment created here, once, before any job starts; a parent run
    that cannot be opened stops the sweep (SystemExit, which Hydra does not turn into a warning)."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        shutil.rmtree(sweep_dir / FAILED_FOLDER, ignore_errors=True)  # an earlier sweep of this folder's
        cfg = TrackingConfig(**OmegaConf.to_container(config.tracking, resolve=True))
        if not cfg.enabled:
            return
        sweep_dir.mkdir(parents=True, exist_ok=True)
        try:
            c = client(cfg.uri)
            exp = experiment_id(cfg, c)
            reap_stale_sweeps(c, cfg, exp, str(sweep_dir.resolve()))
            run = retrying(cfg.uri, c.create_run, exp, run_name=f"sweep {sweep_dir.name}",
                           tags={SWEEP_DIR_TAG: str(sweep_dir.resolve()), HOST_TAG: socket.gethostname(),
                                 PID_TAG: str(os.getpid()), HEARTBEAT_TAG: str(time.time())})
        except Exception as e:
            raise SystemExit(f"tracking: the sweep cannot open its parent run in the MLflow store {cfg.uri}: {e}") from e
        (sweep_dir / PARENT_RUN_FILE).write_text(run.info.run_id)
        (sweep_dir / SWEEP_KEYS_FILE).write_text(json.dumps(sweep_keys(config)))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        """Close the parent run: FINISHED, or FAILED with the failed jobs in ``FAILED_TAG``; a
        sweep with a failed job ends with an error that names each (exit status 1), so that
        ``make reproduce`` and a cluster's job script see it."""
        sweep_dir = Path(config.hydra.sweep.dir)
        failed = failures(sweep_dir)
        names = "; ".join(f"job {f['job']} ({f['label'] or 'no overrides'}): {f['error']}" for f in failed)
        path = sweep_dir / PARENT_RUN_FILE
        if path.is_file():
            uri = config.tracking.uri
            try:
                c, run_id = client(uri), path.read_text()
                if failed:
                    retrying(uri, c.set_tag, run_id, FAILED_TAG, names[:MAX_TAG_LENGTH])
                retrying(uri, c.set_terminated, run_id, RunStatus.to_string(RunStatus.FAILED if failed else RunStatus.FINISHED))
            except Exception as e:
                raise SystemExit(f"tracking: the sweep cannot close its parent run in the MLflow store {uri}: {e}") from e
        if failed:
            raise SystemExit(f"sweep {sweep_dir}: {len(failed)} job(s) failed: {names}")
