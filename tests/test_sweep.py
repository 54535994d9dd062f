"""Tiny sweeps into a temporary MLflow store, then the report, in this process with Hydra's basic
launcher (the joblib and submitit launchers' process boundaries are in test_tracking.py)."""

import json
import time
from concurrent.futures import ThreadPoolExecutor

import mlflow
from mlflow import MlflowClient
import numpy as np
import torch
import pytest

from dvlprob import report
from dvlprob.estimators import LeastSquares
from dvlprob.run import cache
from tests.conftest import SMALL_SIM, run_app


@pytest.fixture
def sweep(tmp_path, store, sim_root):
    """A multirun in this process into the test's folder and store (``tracking.experiment=tiny``)."""
    def run(*overrides):
        proc = run_app("-m", *SMALL_SIM, f"hydra.sweep.dir={tmp_path}/sweep", f"tracking.uri={store}",
                       f"tracking.artifact_root={tmp_path}/artifacts", "tracking.experiment=tiny",
                       f"data.root={sim_root}", f"cache_dir={tmp_path}/cache", "figures=false", *overrides)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return proc
    return run


@pytest.mark.slow
def test_rerun_fills_in_only_what_is_missing_and_reuses_trained_models(tmp_path, sweep):
    first = sweep("estimator=beamsnet", "dvl.bias=0.001", "estimator.trainer.iterations=3")
    assert "skipped" not in first.stdout
    # bias 0.001 with the EKF is done; without it is a new result config (the EKF is not part of
    # the model's config), so it loads the cached model, as bias 0.011 without the EKF loads the
    # one its job with the EKF trained
    again = sweep("estimator=beamsnet", "dvl.bias=0.001,0.011", "ekf.enabled=true,false",
                  "estimator.trainer.iterations=3")
    assert again.stdout.count("already finished (MLflow)") == 1  # bias 0.001 is not run twice
    mlflow.set_tracking_uri(f"sqlite:///{tmp_path}/mlflow.db")
    children = [r for r in mlflow.search_runs(experiment_names=["tiny"], output_format="list")
                if "mlflow.parentRunId" in r.data.tags]
    trained = {(float(r.data.params["dvl.bias"]), r.data.params["ekf.enabled"]): r.data.metrics["train_seconds"]
               for r in children}
    assert len(children) == 4 and trained.keys() == {(b, e) for b in (0.001, 0.011) for e in ("True", "False")}
    assert trained[0.001, "False"] == trained[0.011, "False"] == 0.0
    assert trained[0.001, "True"] > 0 and trained[0.011, "True"] > 0
    assert len(list((tmp_path / "cache").glob("beamsnet-*.pt"))) == 2


def cached_ls(tmp_path, key, fit):
    """``cache.cached_model`` of an LS model with this key under ``tmp_path/cache``, trained by
    ``fit`` (which returns the training time)."""
    return cache.cached_model(str(tmp_path / "cache"), key, LeastSquares(), LeastSquares, fit, "data")


def test_parallel_jobs_that_share_a_model_train_it_once(tmp_path):
    """Two jobs that need the same model, side by side (threads here; the lock is an flock on
    the model's file, which separate opens contend for like separate processes): one trains it
    under the lock, the other waits for it and loads the result. Training takes 0.5 s, so
    without the lock both would find no model and train."""
    calls = []

    def slow_fit(estimator):
        calls.append(1)
        time.sleep(0.5)
        estimator.fit(np.eye(4), np.zeros((4, 3)))
        return 0.5

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(lambda _: cached_ls(tmp_path, "shared", slow_fit), range(2)))
    assert len(calls) == 1 and sorted(seconds for _, seconds in results) == [0.0, 0.5]
    assert [p.name for p in (tmp_path / "cache").glob("*.pt")] == ["ls-shared.pt"]


@pytest.mark.parametrize("name", ["paper", "kernel_ablation", "calibration", "dropout", "scenarios", "scenarios_sim"])
def test_experiment_configs_compose(name):
    proc = run_app(f"+experiment={name}", "--cfg", "hydra", "-p", "hydra.sweeper")
    assert proc.returncode == 0, proc.stderr
    if name == "paper":
        assert "0.001,0.003,0.005,0.007,0.009,0.011" in proc.stdout
        # one bias level per batch, its five estimators (the GPs first): a level warm starts from the last
        assert "max_batch_size: 5" in proc.stdout and "mogpr,mogpr_sensor,beamsnet,ls,ls_honest" in proc.stdout
        assert proc.stdout.index("dvl.bias:") < proc.stdout.index("estimator:")
    elif name == "dropout":
        assert "none,p10,p25,dead3,dead12,outage30,p25_outage30" in proc.stdout and "velocity,beams" in proc.stdout
    elif name.startswith("scenarios"):
        assert "eqn7,misalignment,beam_scale,speed_noise" in proc.stdout
        assert ("ls_honest,ls_selfcal,mogpr_sensor_sweep,mogpr_sensor_mounting,mogpr_sensor_speed,mogpr_sensor_smoothed,"
                "beamsnet,mogpr_sweep") in proc.stdout
    elif name == "calibration":
        assert "0.0,0.005,0.01" in proc.stdout and "ls_honest,ls_selfcal,mogpr_sweep,mogpr_sensor_sweep,beamsnet" in proc.stdout
    else:
        assert "[rbf,matern32,rq]" in proc.stdout and "true,false" in proc.stdout


def test_kernel_ablation_report(tmp_path, sweep):
    sweep("estimator=mogpr", "estimator.kernels=[rbf],[rq]", "estimator.trainer.iterations=3",
          "estimator.cache_rank=16", "ekf.enabled=false")
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    text = report.write(uri, "tiny", tmp_path / "report").read_text()
    mlflow.set_tracking_uri(uri)
    for r in mlflow.search_runs(experiment_names=["tiny"], output_format="list"):
        if "mlflow.parentRunId" not in r.data.tags:
            continue
        kernels = r.data.params["estimator.kernels"]
        row = next(line for line in text.splitlines() if line.startswith(f"| {kernels} | True |"))
        assert f"{r.data.metrics['traj3/velocity_rmse_norm']:.4f}" in row


@pytest.mark.slow
def test_dropout_report_counts_partial_and_skipped_updates(tmp_path, sweep):
    sweep("estimator=ls_honest", "+dropout=none,dead12", "ekf.update=velocity,beams")
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    text = report.write(uri, "tiny", tmp_path / "report").read_text()
    rows = {tuple(c.strip() for c in line.strip("|").split("|")[:2]): line.strip("|").split("|")
            for line in text.splitlines() if line.startswith("| dead12 |") or line.startswith("| none |")}
    beams, velocity = rows[("dead12", "LS (honest R) [beams]")], rows[("dead12", "LS (honest R)")]
    assert [c.strip() for c in beams[6:11]] == ["118", "0", "59", "0", "0"]  # 2 beams x 59 partial updates
    # no LS solution: no DVL update, the motion constraint alone on every ping
    assert [c.strip() for c in velocity[6:11]] == ["0", "0", "0", "59", "0"]
    assert [c.strip() for c in rows[("none", "LS (honest R) [beams]")][6:11]] == ["236", "59", "0", "0", "0"]
    # the oracle on the same beams with each update type, then the floor: what LS rows are judged against
    oracle = next(line for line in text.splitlines() if line.startswith("| dead12 | *calibrated-LS oracle* [beams] |"))
    assert all(float(c) > 0 for c in oracle.strip("|").split("|")[2:6])  # v_N, v_E, v_D, final position
    assert "| dead12 | *calibrated-LS oracle* |" in text and "| (any) | *floor (perfect aiding)* |" in text
    assert "*pure INS*" in text and (tmp_path / "report" / "dropout.png").stat().st_size > 1000
    # drawn again only when what it shows changed: a figure gone, a run's metric
    figure = tmp_path / "report" / "dropout.png"
    drawn = figure.stat().st_mtime_ns
    assert report.write(uri, "tiny", tmp_path / "report").read_text() == text and figure.stat().st_mtime_ns == drawn
    figure.unlink()
    assert report.write(uri, "tiny", tmp_path / "report").read_text() == text and figure.is_file()
    runs = report.collect(uri, "tiny")  # MLflow's column order varies by process, the digest does not
    assert report.drawn_from(uri, "tiny", runs) == report.drawn_from(uri, "tiny", runs[runs.columns[::-1]])
    MlflowClient(uri).log_metric(runs["run_id"][0], "traj3/ekf_rmse_v_north", 123.0)
    assert "123.0" in report.write(uri, "tiny", tmp_path / "report").read_text()


def test_scenario_report_has_a_table_per_dvl_error_with_its_oracle(tmp_path, sweep):
    """One navigation table and one coverage table per DVL error scenario, in the report's order,
    and the figure. The oracle is told the true mounting, so on the same noise its EKF is that of
    eq. (eqn:7) alone, where LS's is not."""
    sweep("estimator=ls_honest", "+dvl_error=speed_noise,misalignment,eqn7")
    text = report.write(f"sqlite:///{tmp_path}/mlflow.db", "tiny", tmp_path / "report").read_text()
    heads = [line for line in text.splitlines() if line.startswith("## ")]
    assert heads == [f"## Trajectory 3, DVL error scenario `{e}`" for e in ("eqn7", "misalignment", "speed_noise")]
    sections = {h.split("`")[1]: body for h, body in zip(heads, text.split("## ")[1:])}

    def row(error, method):
        line = next(x for x in sections[error].splitlines() if x.startswith(f"| 0 | 0.011 | none | {method} |"))
        return [float(c) for c in line.strip("|").split("|")[8:11]]  # EKF v_N, v_E, v_D

    # the oracle's error is its beam noise, here rotated by 1 deg into the configured frame: within
    # 2%; LS turns a 1 deg yaw at ~2 m/s into 0.035 m/s of cross-track error (v_N 0.0153 -> 0.0446)
    assert np.allclose(row("eqn7", "*calibrated-LS oracle*"), row("misalignment", "*calibrated-LS oracle*"), rtol=0.02)
    assert row("misalignment", "LS (honest R)")[0] > 2 * row("eqn7", "LS (honest R)")[0]
    assert all("2σ coverage, low speeds" in body for body in sections.values())
    assert (tmp_path / "report" / "dvl_errors.png").stat().st_size > 1000


def test_a_cached_model_of_an_older_format_is_trained_again(tmp_path, caplog):
    """A file in cache_dir that no longer loads (saved by an older version) is replaced, not fatal."""
    fits = []

    def fit(estimator):
        fits.append(1)
        estimator.fit(np.eye(4), np.eye(4)[:, :3])
        return 1.0

    path = tmp_path / "cache" / "ls-old.pt"
    path.parent.mkdir()
    torch.save({"T": torch.eye(3)}, path)  # a state without the keys the current LS saves
    cache.record_data(path, "data")  # made from the same data
    with caplog.at_level("WARNING", logger="dvlprob"):
        _, seconds = cached_ls(tmp_path, "old", fit)
    assert "does not load" in caplog.text and fits == [1] and seconds == 1.0
    LeastSquares().load(path)  # rewritten by the current version
    assert cached_ls(tmp_path, "old", fit)[1] == 0.0 and fits == [1]


def test_report_labels_name_the_update_and_a_disabled_motion_constraint():
    assert report.label("ls", "propagated", "white", "beams") == "LS (honest R) [beams]"
    assert report.label("mogpr_sensor", None, "white", "velocity", "False") == "MOGPRSensor [no MC]"
    assert report.label("mogpr_sensor", None, "white", "velocity", None) == "MOGPRSensor"  # runs from before the key


def test_a_bias_sweep_warm_starts_each_fit_from_the_previous_one(tmp_path, sweep):
    """Three biases, one after another (the basic launcher), MOGPR by L-BFGS to convergence: the
    first fit starts from the documented init, the second and third from the cached model of the
    nearest bias already trained (its file named in ``training.warm_start``), in at most 1/4 of
    the first's factorisations, to the same loss within 1e-6 relative (input standardisation
    makes a common beam bias the same problem at every bias)."""
    sweep("estimator=mogpr", "estimator.trainer.optimizer=lbfgs", "estimator.trainer.iterations=200",
          "estimator.cache_rank=32", "ekf.enabled=false", "dvl.bias=0.0,0.01,0.03")
    runs = sorted((tmp_path / "sweep").glob("*/metrics.json"), key=lambda p: int(p.parent.name))
    fits = [json.loads(p.read_text())["training"] for p in runs]
    assert [f["warm_start"] is None for f in fits] == [True, False, False], fits
    assert all(f["converged"] for f in fits), fits
    cold = fits[0]
    for warm in fits[1:]:
        assert warm["warm_start"].startswith("mogpr-") and warm["factorisations"] <= cold["factorisations"] / 4, fits
        assert abs(warm["loss"] - cold["loss"]) <= 1e-6 * abs(cold["loss"]), fits
    # the third started from the second (bias 0.01 is nearer 0.03 than 0.0 is)
    second_model = {p.name for p in (tmp_path / "cache").glob("mogpr-*.pt")} - {fits[1]["warm_start"]}
    assert fits[2]["warm_start"] in second_model, (fits, second_model)
