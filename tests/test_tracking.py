"""Sweeps beyond one process, with real processes and a real server: the submitit launcher through
an MLflow server, many writers on one fresh SQLite store, a store opened by another process while
a sweep starts, a job killed mid-fit, a model-cache write killed midway, the server stopped
mid-sweep; and what the MLflow UI shows (experiment kind, run names, descriptions)."""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request

import mlflow
import pytest
from mlflow import MlflowClient

from dvlprob import report, sweep, tracking
from dvlprob.metrics import NAV_KEYS
from tests.conftest import SERVER_GROUP, SMALL_SIM, fork_app, free_port, run_app, wait_status


def dvlprob_args(tmp_path, uri, *overrides, experiment="t"):
    return ["-m", *SMALL_SIM, f"tracking.uri={uri}", f"tracking.artifact_root={tmp_path}/artifacts",
            f"tracking.experiment={experiment}", f"data.root={tmp_path}/sim", f"cache_dir={tmp_path}/cache",
            f"hydra.sweep.dir={tmp_path}/sweep", "figures=false", *overrides]


def children(uri, experiment="t", status=None):
    c = MlflowClient(uri)
    exp = c.get_experiment_by_name(experiment)
    runs = c.search_runs([exp.experiment_id]) if exp else []
    return [r for r in runs if "mlflow.parentRunId" in r.data.tags and (status is None or r.info.status == status)]


def rest(uri, path, body=None):
    """A call of the server's REST API: GET without a body, POST with one."""
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(f"{uri}/api/2.0/mlflow/{path}", data=data, headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=10) as r:
        return json.loads(r.read())


@pytest.mark.slow
@SERVER_GROUP
def test_submitit_sweep_through_a_tracking_server(tmp_path, mlflow_server):
    """An experiment of conf/experiment (scenarios_sim, narrowed to LS and eq. (7)) through
    hydra/launcher=submitit_local from this process, 2 biases as 2 job processes (the same plugin
    and code path as submitit_slurm): a parent and 2 FINISHED children in the server, with their
    metrics and artifacts read back over HTTP; the experiment's kind tag, the runs' names
    (estimator and the sweep's values) and descriptions (headline figures beside the oracle's)
    through the REST API."""
    uri = mlflow_server.uri
    proc = run_app(*dvlprob_args(tmp_path, uri, "+experiment=scenarios_sim", "hydra.sweeper.params={estimator:ls,+dvl_error:eqn7}",
                                 "dvl.bias=0.001,0.011", "hydra/launcher=submitit_local", experiment="sub"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    runs = children(uri, "sub", "FINISHED")
    assert len(runs) == 2 and len({r.data.tags["mlflow.parentRunId"] for r in runs}) == 1
    c = MlflowClient(uri)
    assert c.get_run(runs[0].data.tags["mlflow.parentRunId"]).info.status == "FINISHED"
    for r in runs:
        assert r.data.metrics["traj3/velocity_rmse_z"] > 0 and "traj3/oracle_ekf_rmse_v_north" in r.data.metrics
        assert {"metrics.json", "ekf", "R"} <= {a.path for a in c.list_artifacts(r.info.run_id)}
        local = c.download_artifacts(r.info.run_id, "metrics.json", str(tmp_path / r.info.run_id))
        assert json.loads(open(local).read())["trajectories"]["3"]["velocity_rmse"]["z"] == pytest.approx(
            r.data.metrics["traj3/velocity_rmse_z"])
    # what the UI shows, through the REST API
    exp = rest(uri, "experiments/get-by-name?experiment_name=sub")
    tags = {t["key"]: t["value"] for t in exp["experiment"]["tags"]}
    assert tags[tracking.EXPERIMENT_KIND_TAG] == tracking.EXPERIMENT_KIND
    found = rest(uri, "runs/search", {"experiment_ids": [exp["experiment"]["experiment_id"]]})["runs"]
    names = sorted(r["info"]["run_name"] for r in found if r["info"]["run_name"].startswith("ls"))
    assert names == [f"ls dvl.bias={b} +dvl_error=eqn7 estimator=ls" for b in ("0.001", "0.011")]  # the sweep's keys
    note = next(t["value"] for t in found[0]["data"]["tags"] if t["key"] == tracking.NOTE_TAG)
    assert "v RMSE norm" in note and "oracle" in note and "| 3 |" in note


@pytest.mark.slow
def test_many_writers_at_once_on_a_fresh_sqlite_store(tmp_path):
    """Many writers on one SQLite store that does not exist yet, all started at once: a joblib
    sweep of 4 jobs in 2 worker processes (loky's, fresh interpreters), 3 single-run processes,
    and a process of plain MLflow (no lock of ours) that opens the store as the sweep starts (the
    race of issue 18); the sweep's own process, the singles and the plain one are forked from
    this one, which has dvlprob and MLflow imported. Every run FINISHED with every metric; the
    sweep has its parent with all 4 jobs under it; no "database is locked" or migration error in
    any log; the report reads the sweep back."""
    uri = f"sqlite:///{tmp_path}/fresh.db"
    other = os.fork()
    if other == 0:  # plain MLflow
        code = 1
        try:
            MlflowClient(uri).search_experiments()
            code = 0
        finally:
            os._exit(code)
    sweep = fork_app(tmp_path / "sweep.log", *dvlprob_args(tmp_path, uri, "estimator=ls,ls_honest", "dvl.bias=0.001,0.011",
                                                           "hydra/launcher=joblib", "hydra.launcher.n_jobs=2"))
    singles = {b: fork_app(tmp_path / f"single{b}.log", *dvlprob_args(
        tmp_path, uri, "estimator=ls", f"dvl.bias={b}", f"hydra.run.dir={tmp_path}/run{b}", experiment="singles")[1:])
        for b in (0.002, 0.005, 0.008)}
    statuses = [wait_status(pid) for pid in (other, sweep, *singles.values())]
    outs = [(tmp_path / f"{name}.log").read_text() for name in ("sweep", *(f"single{b}" for b in singles))]
    assert statuses == [0] * 5, (statuses, outs)
    for word in ("OperationalError", "database is locked", "already exists", "UserWarning"):
        assert not any(word in out for out in outs), word
    runs = children(uri, status="FINISHED")
    parents = {r.data.tags["mlflow.parentRunId"] for r in runs}
    assert len(runs) == 4 and len(parents) == 1 and len({frozenset(r.data.metrics) for r in runs}) == 1
    assert MlflowClient(uri).get_run(parents.pop()).info.status == "FINISHED"
    mlflow.set_tracking_uri(uri)
    single = mlflow.search_runs(experiment_names=["singles"], output_format="list")
    assert len(single) == 3 and {r.info.status for r in single} == {"FINISHED"}
    assert {frozenset(r.data.metrics) for r in single} == {frozenset(runs[0].data.metrics)}
    text = report.write(uri, "t", tmp_path / "report").read_text()
    for r in runs:
        if r.data.params["estimator.covariance"] != "constant":
            continue
        bias = float(r.data.params["dvl.bias"])
        row = next(line for line in text.splitlines() if line.startswith(f"| {bias:.3f} | LS |"))
        cells = [re.sub(r"\*", "", c).split()[0] for c in row.strip("|").split("|")[2:]]
        assert cells == [f"{r.data.metrics[f'traj3/ekf_rmse_{k}']:.3f}" for k in NAV_KEYS]
    for name in ("rmse_vs_bias_traj3.png", "r_std_traj3.png", "tracks_traj3.png"):
        assert (tmp_path / "report" / name).stat().st_size > 1000 and name in text


def test_a_sweep_that_cannot_open_its_parent_run_stops_naming_the_store(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    uri = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    proc = run_app(*dvlprob_args(tmp_path, uri, "estimator=ls", "dvl.bias=0.001,0.011"))
    assert proc.returncode != 0 and f"cannot open its parent run in the MLflow store {uri}" in proc.stdout + proc.stderr
    assert not list((tmp_path / "sweep").glob("*/metrics.json"))  # no job ran without its parent


@pytest.mark.slow
def test_a_job_killed_mid_fit_is_marked_killed_and_recomputed(tmp_path, store):
    """Two MOGPR configurations; once the first has FINISHED, SIGKILL the sweep's process (forked
    from this one) while the second trains (its RUNNING run exists). The rerun marks that run
    KILLED (its process is gone), computes that configuration again, and skips the first: one fit
    each in all."""
    uri = store
    args = dvlprob_args(tmp_path, uri, "estimator=mogpr", "estimator.kernels=[rbf],[rq]",
                        "estimator.trainer.iterations=200", "estimator.cache_rank=16")
    pid = fork_app(tmp_path / "sweep.log", *args)
    deadline = time.monotonic() + 120
    # the second's run is RUNNING with its params logged (they follow the run's creation)
    while time.monotonic() < deadline and not (children(uri, status="FINISHED") and any(
            "estimator.kernels" in r.data.params for r in children(uri, status="RUNNING"))):
        time.sleep(0.1)
    os.kill(pid, signal.SIGKILL)
    assert wait_status(pid) == -signal.SIGKILL
    (running,) = children(uri, status="RUNNING")
    assert running.data.params["estimator.kernels"] == '["rq"]'
    assert len(list((tmp_path / "cache").glob("mogpr-*.pt"))) == 1  # killed before its model was saved
    again = run_app(*args)
    assert again.returncode == 0, again.stdout + again.stderr
    assert again.stdout.count("already finished (MLflow)") == 1  # the first is not run again
    runs = {(r.data.params["estimator.kernels"], r.info.status): r for r in children(uri)}
    assert sorted(runs) == [('["rbf"]', "FINISHED"), ('["rq"]', "FINISHED"), ('["rq"]', "KILLED")]
    assert runs['["rq"]', "FINISHED"].data.metrics["train_seconds"] > 0  # fitted in the rerun
    assert len(list((tmp_path / "cache").glob("mogpr-*.pt"))) == 2


def test_a_model_cache_write_killed_midway_is_never_loaded(tmp_path):
    """A process killed while it writes a model to the cache leaves at most its temporary file;
    the next job finds no model, trains and writes one that loads. (The writer is a child forked
    from this process, whose save writes the first bytes of a torch file and then SIGKILLs it.)"""
    from dvlprob.estimators import LeastSquares
    from dvlprob.run import cache

    fits = []

    def cached():
        return cache.cached_model(str(tmp_path / "cache"), "k", LeastSquares(), LeastSquares,
                                  lambda est: fits.append(1) or 1.0, "data")

    pid = os.fork()
    if pid == 0:  # the writer
        def save_half(self, path):
            open(path, "wb").write(b"PK" + b"0" * 100)  # the first bytes of a torch zip, then death
            os.kill(os.getpid(), signal.SIGKILL)

        LeastSquares.save = save_half
        try:
            cached()
        finally:
            os._exit(1)
    assert wait_status(pid) == -signal.SIGKILL
    assert not (tmp_path / "cache" / "ls-k.pt").exists() and list((tmp_path / "cache").glob("ls-k.*.tmp"))
    assert cached()[1] == 1.0 and fits == [1]
    LeastSquares().load(tmp_path / "cache" / "ls-k.pt")


@pytest.mark.slow
@SERVER_GROUP
def test_server_stopped_mid_sweep_then_a_rerun_completes_the_store(tmp_path, mlflow_server, monkeypatch):
    """The server dies (SIGKILL) once the first job has FINISHED: the second job loses it
    mid-job and the third finds it gone; both name its URI, write complete run folders, and the
    sweep exits non-zero. With the server back, a rerun completes the store from those folders
    without computing them again. (The sweep runs in this process; a thread kills the server.)"""
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    server = mlflow_server
    args = dvlprob_args(tmp_path, server.uri, "estimator=ls", "dvl.bias=0.001,0.004,0.011", experiment="down")

    def kill_after_first_job():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not children(server.uri, "down", "FINISHED"):
            time.sleep(0.05)
        server.stop(signal.SIGKILL)

    killer = threading.Thread(target=kill_after_first_job)
    killer.start()
    try:
        first = run_app(*args)
        killer.join()
        out = first.stdout + first.stderr
        assert first.returncode != 0 and out.count(f"the MLflow store at {server.uri} did not answer") >= 2, out
        folders = sorted((tmp_path / "sweep").glob("[0-9]/metrics.json"))
        assert len(folders) == 3 and all(json.loads(f.read_text()).get("complete") for f in folders)
    finally:
        killer.join()
        server.start()
    again = run_app(*args)
    assert again.returncode == 0, again.stdout + again.stderr
    text = again.stdout + again.stderr
    assert text.count("already finished (MLflow)") == 1 and text.count("not computed again") == 2, text
    finished = children(server.uri, "down", "FINISHED")
    assert sorted(r.data.params["dvl.bias"] for r in finished) == ["0.001", "0.004", "0.011"]
    assert len({frozenset(r.data.metrics) for r in finished}) == 1 and len(finished[0].data.metrics) > 50


def test_what_counts_as_stale():
    """A RUNNING run is stale when its heartbeat is older than stale_after_s, or when it was started
    on this host by a process that is gone; a live process with a fresh heartbeat is not."""
    now, host = time.time(), socket.gethostname()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    fresh = {tracking.HEARTBEAT_TAG: str(now), tracking.HOST_TAG: host, tracking.PID_TAG: str(os.getpid())}
    assert not tracking.is_stale(fresh, 300.0, now)
    assert tracking.is_stale({**fresh, tracking.HEARTBEAT_TAG: str(now - 301)}, 300.0, now)
    assert tracking.is_stale({**fresh, tracking.PID_TAG: str(dead.pid)}, 300.0, now)
    assert not tracking.is_stale({**fresh, tracking.HOST_TAG: "another-host", tracking.PID_TAG: str(dead.pid)}, 300.0, now)


def test_a_parent_run_left_by_a_dead_sweep_is_marked_killed(tmp_path, store):
    """The next sweep of the same folder marks KILLED the parent run that a sweep which died left
    RUNNING (its process is gone); a parent of another folder, or of a live sweep, is left alone."""
    from dvlprob.config import TrackingConfig

    cfg = TrackingConfig(uri=store, artifact_root=str(tmp_path / "artifacts"), experiment="s")
    c = tracking.client(store)
    exp = tracking.experiment_id(cfg, c)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    tags = {tracking.HOST_TAG: socket.gethostname(), tracking.PID_TAG: str(dead.pid)}
    mine = c.create_run(exp, tags={**tags, tracking.SWEEP_DIR_TAG: "/sweeps/a"}).info.run_id
    other_folder = c.create_run(exp, tags={**tags, tracking.SWEEP_DIR_TAG: "/sweeps/b"}).info.run_id
    live = c.create_run(exp, tags={**tags, tracking.PID_TAG: str(os.getpid()), tracking.SWEEP_DIR_TAG: "/sweeps/a"}).info.run_id
    sweep.reap_stale_sweeps(c, cfg, exp, "/sweeps/a")
    assert [c.get_run(r).info.status for r in (mine, other_folder, live)] == ["KILLED", "RUNNING", "RUNNING"]


def test_ui_address_opens_the_experiments_runs_table(tmp_path, store):
    """``make ui``'s address per experiment: the MLflow 3 UI's route to its runs table (a route
    the installed UI bundle has), with the id the store gave it; an empty store gets
    ``tracking.experiment``, made with its experiment-kind tag."""
    from pathlib import Path
    from dvlprob.config import TrackingConfig

    cfg = TrackingConfig(uri=store, artifact_root=str(tmp_path / "artifacts"))
    (only,) = tracking.ui_addresses(cfg, "http://127.0.0.1:5000/").items()
    exp = MlflowClient(cfg.uri).get_experiment_by_name("dvlprob")
    assert only == ("dvlprob", f"http://127.0.0.1:5000/#/experiments/{exp.experiment_id}/runs")
    assert exp.tags[tracking.EXPERIMENT_KIND_TAG] == tracking.EXPERIMENT_KIND
    sweep_id = MlflowClient(cfg.uri).create_experiment("paper")
    assert tracking.ui_addresses(cfg, "http://h:1")["paper"] == f"http://h:1/#/experiments/{sweep_id}/runs"
    bundle = Path(mlflow.__file__).parent / "server" / "js" / "build" / "static" / "js"
    route = tracking.RUNS_ROUTE.format(id=":experimentId").lstrip("#/")
    assert any(route in f.read_text(errors="ignore") for f in bundle.glob("main.*.js")), route


def test_ctrl_c_in_a_run_marks_it_killed_keeps_what_was_solved_and_exits_130(tmp_path, store, sim_root, monkeypatch):
    """Ctrl-C while the second test trajectory is scored: exit 130 with one line, the MLflow run
    KILLED (not FAILED), and metrics.json holding the first trajectory (written after each one)."""
    from dvlprob.run import job, scores

    score = scores.score_trajectory
    done = []

    def interrupted(traj, *args, **kwargs):
        if done:
            raise KeyboardInterrupt
        done.append(traj.label)
        return score(traj, *args, **kwargs)

    monkeypatch.setattr(job, "score_trajectory", interrupted)
    out = tmp_path / "run"
    r = run_app(*SMALL_SIM, "data.train=[1]", "data.test=[2,3]", f"data.root={sim_root}", f"tracking.uri={store}",
                f"tracking.artifact_root={tmp_path}/artifacts", "tracking.experiment=t", "estimator=ls", "figures=false",
                f"cache_dir={tmp_path}/cache", "hydra.mode=RUN", f"hydra.run.dir={out}")
    assert r.returncode == 130 and "interrupted" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert [run.info.status for run in MlflowClient(store).search_runs(
        [MlflowClient(store).get_experiment_by_name("t").experiment_id])] == ["KILLED"]
    kept = json.loads((out / "metrics.json").read_text())
    assert done == ["2"] and list(kept["trajectories"]) == ["2"] and not kept.get("complete")
