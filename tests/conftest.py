"""Shared test fixtures. ``make test`` has 4 minutes on 2 cores, and the tests of over ~8 s of
CPU each are marked ``slow`` (``make test-slow``; CI runs both tiers, pyproject's ``markers``).
What many tests need is made once per session: an MLflow store with its schema migrated (about
1 s of alembic per new store), the small simulated missions, and the trained models
(``mission_sensor`` and ``constant_error_sensor`` below). Hydra jobs
run in this process through the app's own entry point (``run_app``); a subprocess is used only
where the process boundary is what a test checks.

The tests run in one worker process per core (pytest-xdist, ``-n`` in pyproject's addopts), each
with one BLAS and OpenMP thread: on 2 cores that is 1.5x faster than one process whose numpy and
torch use both (measured: the suite 216 s against 326 s), since most of the work is small matrices
in Python loops (the filter), where a second thread only waits."""

import io
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import pytest

#: One BLAS and OpenMP thread per test worker (see above); set before numpy or torch is first
#: imported, which none of the imports above does.
for variable in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(variable, "1")

ROOT = Path(__file__).resolve().parents[1]
#: Absolute, so that links made to it from a tmp dir resolve (the Makefile passes a relative path).
AKIT = Path(os.environ.get("DVLPROB_DATA", ROOT.parent / "shared" / "data" / "A-KIT")).resolve()
#: A small simulated split that keeps the end-to-end runs quick.
SMALL_SIM = ["data=sim", "data.sim.n_trajectories=3", "data.sim.duration_s=60", "data.sim.gt_samples=60",
             "data.train=[1,2]", "data.test=[3]"]


@pytest.fixture(scope="session")
def akit_root() -> Path:
    if not (AKIT / "Trajectory12").is_dir():
        pytest.skip(f"A-KIT data not found at {AKIT} (set DVLPROB_DATA)")
    return AKIT


def metric_numbers(tree) -> Iterator[tuple[str, float]]:
    """Every numeric leaf of a metrics.json tree with its path, less those that time a step
    (``benchmarks/reference_metrics.py``'s ``leaves``)."""
    from benchmarks.reference_metrics import leaves

    for path, value in leaves(tree):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            yield path, float(value)


@dataclass
class Completed:
    """What a run of the app left: its exit status and what it printed (as ``subprocess.run``)."""

    returncode: int
    stdout: str
    stderr: str


def run_app(*args: str) -> Completed:
    """``python -m dvlprob *args`` in this process: the same entry point (``dvlprob.app.main``),
    with ``CI`` set as in the subprocess runs, stdout and stderr captured and the exit status
    taken from ``SystemExit``. Hydra's global state and the logging set-up it installs for the
    job are undone afterwards."""
    from hydra.core.global_hydra import GlobalHydra

    from dvlprob import app

    out, err = io.StringIO(), io.StringIO()
    argv, ci = sys.argv, os.environ.get("CI")
    root, handlers, level = logging.getLogger(), logging.getLogger().handlers[:], logging.getLogger().level
    sys.argv, os.environ["CI"] = ["dvlprob", *args], "1"
    code = 0
    try:
        with redirect_stdout(out), redirect_stderr(err):
            try:
                app.main()
            except SystemExit as e:
                if isinstance(e.code, str):  # what the interpreter would print on its way out
                    print(e.code, file=sys.stderr)
                code = e.code if isinstance(e.code, int) else int(e.code is not None)
    finally:
        sys.argv = argv
        if ci is None:
            os.environ.pop("CI")
        else:
            os.environ["CI"] = ci
        GlobalHydra.instance().clear()
        for h in root.handlers[:]:
            if h not in handlers:
                root.removeHandler(h)
                h.close()
        root.handlers[:] = handlers
        root.setLevel(level)
    return Completed(code, out.getvalue(), err.getvalue())


@pytest.fixture(scope="session")
def mlflow_template(tmp_path_factory) -> Path:
    """An empty MLflow SQLite store whose schema is migrated: copied into each test that needs a
    store of its own (``store``). One migration (~3 s of CPU) for the session: xdist's workers
    share the session's folder above their own temporary ones, and the first to get there makes it under a
    lock (``dvlprob.files.file_lock``) while the other waits."""
    import mlflow

    from dvlprob.files import file_lock

    base = tmp_path_factory.getbasetemp()
    path = (base.parent if "PYTEST_XDIST_WORKER" in os.environ else base) / "mlflow-template.db"
    with file_lock(path.with_suffix(".lock")):
        if not path.exists():
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            mlflow.MlflowClient(f"sqlite:///{tmp}").search_experiments()
            tmp.rename(path)
    return path


@pytest.fixture
def store(tmp_path, mlflow_template) -> str:
    """The URI of a test's own MLflow store (``tmp_path/mlflow.db``), already migrated."""
    shutil.copy(mlflow_template, tmp_path / "mlflow.db")
    return f"sqlite:///{tmp_path}/mlflow.db"


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory) -> Path:
    """The simulator's cache for the whole session: each mission set is simulated once."""
    return tmp_path_factory.mktemp("sim")


@pytest.fixture(scope="session")
def mission_sensor():
    """MOGPRSensor (defaults, exact variance) trained on the simulated MISSIONS with per-beam
    biases and a 1% scale factor (``tests.sensor_data``)."""
    from dvlprob.estimators import MOGPRSensor
    from tests.sensor_data import MISSION_S, MISSIONS, missions

    return MOGPRSensor(cache_rank=0).fit(*missions(MISSIONS, (1.0, 2.5), duration=MISSION_S))


@pytest.fixture(scope="session")
def constant_error_sensor():
    """MOGPRSensor (defaults, exact variance) trained on a constant beam error
    (``tests.sensor_data.constant_error_missions``)."""
    from dvlprob.estimators import MOGPRSensor
    from tests.sensor_data import constant_error_missions

    return MOGPRSensor(cache_rank=0).fit(*constant_error_missions())


#: What ``make server`` sets: no GenAI job runner (eight huey worker processes the store does not need).
SERVER_ENV = {"MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Server:
    """A real ``mlflow server`` on a loopback port, as ``make server`` starts it: a SQLite
    backend and proxied artifacts in ``folder``."""

    folder: Path
    port: int
    proc: subprocess.Popen | None = None

    @property
    def uri(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def launch(self) -> "Server":
        """Start the process; ``wait`` for it to answer."""
        self.proc = subprocess.Popen(
            [str(Path(sys.executable).parent / "mlflow"), "server", "--backend-store-uri",
             f"sqlite:///{self.folder}/server.db", "--artifacts-destination", str(self.folder / "artifacts"),
             "--host", "127.0.0.1", "--port", str(self.port), "--workers", "1"],
            stdout=open(self.folder / "server.log", "a"), stderr=subprocess.STDOUT, start_new_session=True,
            env={**os.environ, **SERVER_ENV})
        return self

    def wait(self, timeout_s: float = 60.0) -> "Server":
        """Until ``/health`` answers 200."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(f"{self.uri}/health", timeout=1) as r:
                    if r.status == 200:
                        return self
            except OSError:
                time.sleep(0.2)
        raise RuntimeError(f"mlflow server on {self.uri} did not answer /health: {(self.folder / 'server.log').read_text()}")

    def start(self) -> "Server":
        return self.launch().wait()

    def stop(self, sig: int = signal.SIGTERM) -> None:
        """Stop it by its pid (and its workers: it leads its own process group); SIGKILL is a crash."""
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


#: Modules whose tests start processes of their own (jobs, servers) and wait on them: they are
#: given out first, so that those processes overlap the other worker's tests instead of running
#: alone at the end (measured: one worker then idled 30 s of a 446 s suite).
FIRST = ("tests/test_tracking.py",)


def pytest_collection_modifyitems(session, config, items):
    items.sort(key=lambda item: item.nodeid.split("::")[0] not in FIRST)  # stable: the rest keep their order


#: The mark of the tests that use ``mlflow_server``: one worker runs them all, so that one server
#: is started (~10 s of CPU, mostly imports) in a session.
SERVER_GROUP = pytest.mark.xdist_group("mlflow_server")


@pytest.fixture(scope="session")
def mlflow_server():
    """A tracking server for the session, started when the first test asks for it; tests use
    experiments of their own in it."""
    server = Server(Path(tempfile.mkdtemp(prefix="dvlprob-mlflow-server-")), free_port()).start()
    yield server
    server.stop()
    shutil.rmtree(server.folder, ignore_errors=True)


def fork_app(log: Path, *args: str) -> int:
    """``python -m dvlprob *args`` in a new process forked from this one, which has the package
    imported already (a fresh interpreter spends ~4 s importing torch and MLflow): the child
    runs ``run_app``, writes what it printed to ``log`` and exits with its status. Returns the
    child's pid (``os.waitpid`` it). For jobs that run no parallel torch code: a forked child
    must not use a thread pool the parent started."""
    import dvlprob.app  # noqa: F401  (what the child would import: in the parent, before the fork)
    import dvlprob.run.job  # noqa: F401
    import mlflow.store.tracking.sqlalchemy_store  # noqa: F401  (a SQLite store's, ~2 s of imports)
    from dvlprob import tracking

    tracking.latest_schema_revision()  # cached per process: alembic reads every migration for it

    pid = os.fork()
    if pid == 0:  # the child
        code = 1
        try:
            result = run_app(*args)
            log.write_text(result.stdout + result.stderr)
            code = result.returncode
        finally:
            os._exit(code)
    return pid


def wait_status(pid: int) -> int:
    """The exit status of a forked child (``os.waitpid``)."""
    return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
