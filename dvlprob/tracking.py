"""MLflow tracking: one run per job; params are the flattened resolved config.

The store is a SQLite file (default ``runs/mlflow.db``, artifacts under ``runs/mlartifacts``) or a
tracking server (``tracking.uri=http://host:port``, ``make server``: artifacts proxied, so jobs need
no shared filesystem). A Hydra multirun is one parent run (``dvlprob.sweep.SweepCallback``) with a
child run per job; each run carries its config's key (``CONFIG_KEY_TAG``): a rerun skips what finished.

Many writers, one store. Everything that touches MLflow goes through here, so the help SQLite
needs is in one place:

- a busy timeout on every SQLite connection (``SQLITE_BUSY_TIMEOUT_S``), so that parallel
  writers wait for the lock instead of failing with "database is locked" (mlflow/mlflow#6490);
- the first open of a store (its schema migration) and the creation of an experiment under an
  exclusive file lock beside the SQLite file, so that two processes never migrate the same
  fresh store at once (daizutabi/hydraflow#245) nor create the same experiment twice
  (mlflow/mlflow#4123); a server's experiment-exists answer is taken as the experiment;
- retries with backoff while the database is locked, and a clear error (naming the URI) when
  the store is not there, after MLflow's own few HTTP retries.

A job that cannot reach the store still computes and writes its run folder; ``Tracker`` records
the first failure and ``raise_if_unavailable`` ends the job with it, naming the URI. Runs hold a
heartbeat tag, their host and pid, so that a run left RUNNING by a killed job is found stale
(``reap_stale``) and marked KILLED; a job stopped by Ctrl-C marks its own run KILLED."""

from __future__ import annotations

import functools
import json
import logging
import os
import socket
import sqlite3
import threading
import time
from contextlib import contextmanager
from enum import Enum
from pathlib import Path
from typing import Any, Callable, Iterator, TypeVar

from mlflow import MlflowClient
from mlflow.entities import Metric, Param, RunStatus, RunTag
from mlflow.exceptions import MlflowException

from dvlprob.config import TrackingConfig
from dvlprob.files import file_lock

log = logging.getLogger(__name__)
T = TypeVar("T")
#: MLflow's limit on a parameter value's length (characters).
MAX_PARAM_LENGTH = 6000
CONFIG_KEY_TAG = "dvlprob.config_key"
#: The content of the data files a run was made from (``dvlprob.run.cache.data_key``).
DATA_KEY_TAG = "dvlprob.data_key"
HEARTBEAT_TAG, HOST_TAG, PID_TAG = "dvlprob.heartbeat", "dvlprob.host", "dvlprob.pid"
SWEEP_DIR_TAG = "dvlprob.sweep_dir"
#: What the report calls a run's estimator and whether it is a classical baseline
#: (``Estimator.title``, ``Estimator.baseline``), so that reading a sweep back needs no estimator
#: class (and no torch).
TITLE_TAG, BASELINE_TAG = "dvlprob.estimator_title", "dvlprob.estimator_baseline"
#: MLflow 3's experiment-kind tag: the UI then opens the experiment on its runs, as a model
#: training experiment, not on the GenAI overview.
EXPERIMENT_KIND_TAG, EXPERIMENT_KIND = "mlflow.experimentKind", "custom_model_development"
NOTE_TAG = "mlflow.note.content"
#: MLflow's limits on one log_batch call are 1000 metrics and 100 params.
MAX_BATCH_METRICS, MAX_BATCH_PARAMS = 1000, 100
#: How long a SQLite writer waits for the database lock [s] (sqlite3's default is 5 s; a sweep's
#: jobs log a few hundred metrics each, so contention lasts milliseconds, but a migration lasts ~1 s).
SQLITE_BUSY_TIMEOUT_S = 60
#: Retries of a locked SQLite database, with exponential backoff from RETRY_BASE_S (a server's
#: own REST client retries the rest).
RETRIES, RETRY_BASE_S = 5, 0.5
LOCKED = "database is locked"
#: Words of an error that says the store is not there (after MLflow's own HTTP retries).
UNREACHABLE = ("Connection refused", "Max retries exceeded", "Connection aborted", "Failed to establish",
               "unable to open database file")
#: How long to wait for another process's migration of a fresh SQLite store [s] (one takes ~1 s).
MIGRATION_WAIT_S = 60.0
#: MLflow retries a failed HTTP request this many times (its default, 7 with backoff factor 2,
#: is minutes): a job learns in seconds that its server is down, and still writes its folder.
HTTP_RETRIES = 2
os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", str(HTTP_RETRIES))


class TrackingUnavailable(RuntimeError):
    """The store did not answer; the message names its URI."""


def flatten(tree: Any, prefix: str = "") -> dict[str, str]:
    """``{"a": {"b": 1}} -> {"a.b": "1"}``; lists are kept whole as JSON."""
    if isinstance(tree, dict):
        out: dict[str, str] = {}
        for key, value in tree.items():
            out.update(flatten(value, f"{prefix}{key}."))
        return out
    value = tree.value if isinstance(tree, Enum) else tree  # "propagated", not "LSCovariance.propagated"
    return {prefix[:-1]: (json.dumps(value) if isinstance(value, list) else str(value))[:MAX_PARAM_LENGTH]}


def sqlite_path(uri: str) -> Path | None:
    """The file of a ``sqlite:///`` store, else None."""
    return Path(uri[len("sqlite:///"):].split("?")[0]) if uri.startswith("sqlite:///") else None


def store_uri(uri: str) -> str:
    """The URI MLflow is given: a SQLite store with its busy timeout (a query the SQLAlchemy
    pysqlite dialect passes to ``sqlite3.connect``)."""
    if sqlite_path(uri) is not None and "timeout=" not in uri:
        return f"{uri}{'&' if '?' in uri else '?'}timeout={SQLITE_BUSY_TIMEOUT_S}"
    return uri


@contextmanager
def store_lock(uri: str) -> Iterator[None]:
    """An exclusive lock of a SQLite store's ``.lock`` file beside it (no-op for a server)."""
    path = sqlite_path(uri)
    if path is None:
        yield
        return
    with file_lock(path.with_name(path.name + ".lock")):
        yield


def retrying(uri: str, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)``, retried with backoff while the SQLite database is locked; a store
    that is not there is a TrackingUnavailable that names it."""
    for attempt in range(RETRIES + 1):
        try:
            return fn(*args, **kwargs)
        except Exception as e:  # MLflow wraps SQLAlchemy's and requests' errors in its own
            if LOCKED in str(e) and attempt < RETRIES:
                time.sleep(RETRY_BASE_S * 2**attempt)
                continue
            if LOCKED in str(e) or any(word in str(e) for word in UNREACHABLE) or isinstance(e, OSError):
                raise TrackingUnavailable(f"tracking: the MLflow store at {uri} did not answer: {e}") from e
            raise
    raise AssertionError("unreachable")


@functools.lru_cache(maxsize=1)
def latest_schema_revision() -> str:
    """MLflow's head schema revision, once per process (alembic reads every migration for it)."""
    from mlflow.store.db.utils import _get_latest_schema_revision

    return _get_latest_schema_revision()


def schema_ready(path: Path) -> bool:
    """Whether a SQLite store's schema migration is done: its alembic version is MLflow's head
    and no migration's temporary table is left (read with sqlite3, without migrating anything)."""
    try:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=SQLITE_BUSY_TIMEOUT_S) as db:
            tables = {row[0] for row in db.execute("select name from sqlite_master where type = 'table'")}
            if "alembic_version" not in tables or any(t.startswith("_alembic_tmp") for t in tables):
                return False
            return db.execute("select version_num from alembic_version").fetchone() == (latest_schema_revision(),)
    except sqlite3.Error:
        return False


def prepare_sqlite(path: Path) -> None:
    """A fresh SQLite store is created migrated in one step: the schema is built in a private
    file, which is then hard-linked into place unless the store appeared meanwhile. A store that
    exists is waited for until its migration (by whichever process made it) is done, so that no
    two migrations ever run on one file (MLflow's tracking store migrates without a lock)."""
    if not path.exists():
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            MlflowClient(f"sqlite:///{tmp}").search_experiments(max_results=1)
            os.link(tmp, path)
        except FileExistsError:
            pass  # another process made it first: wait for it below
        finally:
            tmp.unlink(missing_ok=True)
    deadline = time.monotonic() + MIGRATION_WAIT_S
    while not schema_ready(path) and time.monotonic() < deadline:
        time.sleep(RETRY_BASE_S)


def client(uri: str) -> MlflowClient:
    """An MlflowClient of the store; a SQLite store is first made ready (``prepare_sqlite``)
    under its lock, which every dvlprob process takes."""
    with store_lock(uri):
        path = sqlite_path(uri)
        if path is not None:
            prepare_sqlite(path)
        c = MlflowClient(store_uri(uri))
        retrying(uri, c.search_experiments, max_results=1)  # opens the store
    return c


def experiment_id(cfg: TrackingConfig, c: MlflowClient | None = None) -> str:
    """The id of ``tracking.experiment``, created (under the store's lock) when it is new, with
    its artifacts under ``artifact_root`` for a SQLite store (a server keeps its own) and the
    experiment-kind tag of a model-training experiment."""
    c = c or client(cfg.uri)
    with store_lock(cfg.uri):
        found = retrying(cfg.uri, c.get_experiment_by_name, cfg.experiment)
        if found is None:
            location = None
            if sqlite_path(cfg.uri) is not None:
                root = Path(cfg.artifact_root).resolve()
                root.mkdir(parents=True, exist_ok=True)
                location = root.as_uri()
            try:
                exp_id = retrying(cfg.uri, c.create_experiment, cfg.experiment, artifact_location=location)
            except MlflowException as e:  # another writer created it first (a server has no file lock)
                if "RESOURCE_ALREADY_EXISTS" not in str(e.error_code):
                    raise
                exp_id = retrying(cfg.uri, c.get_experiment_by_name, cfg.experiment).experiment_id
        else:
            exp_id = found.experiment_id
        if found is None or found.tags.get(EXPERIMENT_KIND_TAG) != EXPERIMENT_KIND:
            retrying(cfg.uri, c.set_experiment_tag, exp_id, EXPERIMENT_KIND_TAG, EXPERIMENT_KIND)
    return exp_id


#: The MLflow 3 UI's route to an experiment's runs table (a fresh browser at the store's plain
#: address lands on the GenAI overview, "Send your first trace").
RUNS_ROUTE = "#/experiments/{id}/runs"


def ui_addresses(cfg: TrackingConfig, base: str) -> dict[str, str]:
    """The address of each experiment's runs table on the UI served at ``base``
    (``http://127.0.0.1:5000``), by name; ``tracking.experiment`` is made when the store has none."""
    c = client(cfg.uri)
    found = {e.name: e.experiment_id for e in retrying(cfg.uri, c.search_experiments) if e.name != "Default"}
    if not found:
        found = {cfg.experiment: experiment_id(cfg, c)}
    return {name: f"{base.rstrip('/')}/{RUNS_ROUTE.format(id=i)}" for name, i in sorted(found.items())}


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def is_stale(tags: dict[str, str], stale_after_s: float, now: float) -> bool:
    """A RUNNING run nobody runs: its heartbeat is older than ``stale_after_s``, or it was
    started on this host by a process that is gone."""
    return now - float(tags.get(HEARTBEAT_TAG, 0.0)) > stale_after_s or gone_on_this_host(tags)


def gone_on_this_host(tags: dict[str, str]) -> bool:
    """A run's process (its host and pid tags) ran on this host and is gone."""
    return tags.get(HOST_TAG) == socket.gethostname() and not pid_alive(int(tags.get(PID_TAG, "-1")))


class Run:
    """The active run, or a stand-in that logs nothing (tracking off, or the store gone): its
    logging calls go on while the store answers, and otherwise record the failure in ``tracker``."""

    def __init__(self, tracker: "Tracker", run_id: str | None):
        self.tracker, self.run_id = tracker, run_id

    def call(self, method: str, *args: Any, **kwargs: Any) -> None:
        """``client.<method>(run_id, *args)`` while the run is live and the store answers."""
        if self.run_id is not None and self.tracker.error is None:
            try:
                retrying(self.tracker.cfg.uri, getattr(self.tracker.client, method), self.run_id, *args, **kwargs)
            except TrackingUnavailable as e:
                self.tracker.error = e
                log.error("%s (the run folder is still written)", e)

    def log_metrics(self, metrics: dict[str, float]) -> None:
        stamp, items = int(time.time() * 1000), list(metrics.items())
        for start in range(0, len(items), MAX_BATCH_METRICS):
            self.call("log_batch", metrics=[Metric(k, float(v), stamp, 0) for k, v in items[start:start + MAX_BATCH_METRICS]])

    def log_params(self, params: dict[str, str]) -> None:
        items = list(params.items())
        for start in range(0, len(items), MAX_BATCH_PARAMS):
            self.call("log_batch", params=[Param(k, v) for k, v in items[start:start + MAX_BATCH_PARAMS]])

    def set_tags(self, tags: dict[str, Any]) -> None:
        self.call("log_batch", tags=[RunTag(k, str(v)) for k, v in tags.items()])

    def log_artifact(self, path: Path | str, folder: str | None = None) -> None:
        self.call("log_artifact", str(path), folder)


class Tracker:
    """The store of ``tracking`` for one job: it opens lazily, and the first failure to reach
    it is kept (``error``) rather than raised, so that the job computes and writes its folder."""

    def __init__(self, cfg: TrackingConfig):
        self.cfg = cfg
        self.error: TrackingUnavailable | None = None
        self._client: MlflowClient | None = None
        self._experiment: str | None = None

    @property
    def client(self) -> MlflowClient:
        if self._client is None:
            self._client = client(self.cfg.uri)
        return self._client

    @property
    def experiment(self) -> str:
        if self._experiment is None:
            self._experiment = experiment_id(self.cfg, self.client)
        return self._experiment

    def available(self) -> bool:
        """Whether tracking is on and the store answers (opening it on the first call)."""
        if not self.cfg.enabled or self.error is not None:
            return False
        try:
            self.experiment
        except TrackingUnavailable as e:
            self.error = e
            log.error("%s (the run folder is still written)", e)
            return False
        return True

    def runs(self, key: str, status: str) -> list:
        return retrying(self.cfg.uri, self.client.search_runs, [self.experiment],
                        filter_string=f"tags.`{CONFIG_KEY_TAG}` = '{key}' and attributes.status = '{status}'")

    def reap_stale(self, key: str) -> list[str]:
        """Mark the RUNNING runs of this config that nobody runs (``is_stale``) KILLED."""
        now, killed = time.time(), []
        for run in self.runs(key, "RUNNING"):
            if is_stale(run.data.tags, self.cfg.stale_after_s, now):
                retrying(self.cfg.uri, self.client.set_terminated, run.info.run_id, RunStatus.to_string(RunStatus.KILLED))
                log.warning("MLflow run %s of config %s was left RUNNING by a job that is gone: marked KILLED",
                            run.info.run_id, key)
                killed.append(run.info.run_id)
        return killed

    def finished(self, key: str, data: str) -> str | None:
        """The id of a FINISHED run with this config key made from the same data (its ``DATA_KEY_TAG``;
        a run made before the tag, or from data since changed, is not it), after reaping stale
        ones, if any; None also when the store does not answer (the job computes, fails at the end)."""
        if not self.available():
            return None
        try:
            self.reap_stale(key)
            found = [r for r in self.runs(key, "FINISHED") if r.data.tags.get(DATA_KEY_TAG) == data]
        except TrackingUnavailable as e:
            self.error = e
            return None
        return found[0].info.run_id if found else None

    @contextmanager
    def run(self, params: dict[str, Any], key: str, tags: dict[str, str] | None = None,
            parent_run_id: str | None = None, name: str | None = None) -> Iterator[Run]:
        """An MLflow run (FAILED if the body raises, KILLED on Ctrl-C), tagged with the config key, the parent run,
        the host and pid, with a heartbeat tag refreshed every ``heartbeat_s`` from a thread, and
        the flattened ``params``; a stand-in when the store is off or gone."""
        if not self.available():
            yield Run(self, None)
            return
        tags = {**(tags or {}), CONFIG_KEY_TAG: key, HOST_TAG: socket.gethostname(), PID_TAG: str(os.getpid()),
                HEARTBEAT_TAG: str(time.time())}
        if parent_run_id:
            tags["mlflow.parentRunId"] = parent_run_id
        try:
            info = retrying(self.cfg.uri, self.client.create_run, self.experiment, run_name=name or self.cfg.run_name,
                            tags=tags).info
        except TrackingUnavailable as e:
            self.error = e
            yield Run(self, None)
            return
        run = Run(self, info.run_id)
        run.log_params(flatten(params))
        log.info("MLflow run %s in %s", info.run_id, self.cfg.uri)
        stop = threading.Event()
        beat = threading.Thread(target=self._heartbeat, args=(info.run_id, stop), daemon=True)
        beat.start()
        status = RunStatus.FAILED
        try:
            yield run
            status = RunStatus.FINISHED
        except KeyboardInterrupt:  # Ctrl-C: the run was stopped, not failed
            status = RunStatus.KILLED
            raise
        finally:
            stop.set()
            beat.join()
            if self.error is None:
                try:
                    retrying(self.cfg.uri, self.client.set_terminated, info.run_id, RunStatus.to_string(status))
                except TrackingUnavailable as e:
                    self.error = e

    def _heartbeat(self, run_id: str, stop: threading.Event) -> None:
        while not stop.wait(self.cfg.heartbeat_s):
            try:
                self.client.set_tag(run_id, HEARTBEAT_TAG, str(time.time()))
            except Exception:  # the main thread finds out, and says so
                return

    def raise_if_unavailable(self) -> None:
        if self.error is not None:
            raise self.error
