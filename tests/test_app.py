"""The Hydra app end to end, as a user runs it: ``python -m dvlprob`` with overrides."""

import json
import subprocess
import sys
from pathlib import Path

import mlflow
import numpy as np
import pandas as pd
import pytest

from tests.conftest import ROOT, SMALL_SIM, run_app


@pytest.fixture
def dvlprob(tmp_path, store, sim_root):
    """``python -m dvlprob`` in this process, into the test's folder and migrated MLflow store,
    with the session's simulator cache (``data.root`` can be overridden) and no per-run PNGs
    (``figures=true`` where a test looks at them)."""
    def run(*overrides, check=True):
        proc = run_app(f"hydra.run.dir={tmp_path}/run", f"tracking.uri={store}",
                       f"tracking.artifact_root={tmp_path}/artifacts", f"data.root={sim_root}",
                       f"cache_dir={tmp_path}/cache", "figures=false", *overrides)
        if check and proc.returncode != 0:
            raise AssertionError(f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
        return proc
    return run


def logged_metrics(tmp_path):
    mlflow.set_tracking_uri(f"sqlite:///{tmp_path}/mlflow.db")
    (run,) = mlflow.search_runs(experiment_names=["dvlprob"], output_format="list")
    return run


def test_ls_run_on_simulator_logs_to_mlflow(tmp_path, dvlprob):
    proc = dvlprob(*SMALL_SIM, "dvl.bias=0.011", "dvl.noise_std=0.0", "figures=true")
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["estimator"] == "ls"
    rmse = metrics["trajectories"]["3"]["velocity_rmse"]
    # noise-free beams with a common bias: LS is off by exactly b / cos(theta) on z
    np.testing.assert_allclose([rmse["x"], rmse["y"], rmse["z"]], [0, 0, 0.011 / np.cos(np.deg2rad(20))], atol=1e-9)
    assert "velocity RMSE" in proc.stdout
    run = logged_metrics(tmp_path)
    assert run.info.status == "FINISHED"
    assert run.data.metrics["traj3/velocity_rmse_z"] == pytest.approx(rmse["z"])
    assert run.data.params["dvl.bias"] == "0.011" and run.data.params["data.sim.duration_s"] == "60.0"
    client = mlflow.MlflowClient()
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"metrics.json", "config_resolved.json", "ekf", "R"} <= artifacts
    assert {a.path for a in client.list_artifacts(run.info.run_id, "ekf")} == {"ekf/ekf_3.csv", "ekf/ekf_3.png", "ekf/ekf_3.geojson"}
    ekf = metrics["trajectories"]["3"]
    assert set(ekf["ekf_rmse"]) == {"v_north", "v_east", "v_down", "roll_deg", "pitch_deg", "yaw_deg"}
    assert run.data.metrics["traj3/ekf_rmse_v_north"] == pytest.approx(ekf["ekf_rmse"]["v_north"])
    assert run.data.metrics["traj3/position_error_final_m"] == pytest.approx(ekf["position_error_final_m"])
    frame = pd.read_csv(tmp_path / "run" / "ekf_3.csv")
    assert len(frame) == 59 and np.isfinite(frame[["v_north", "P_yaw_deg", "b_a_x"]].to_numpy()).all()
    r_trace = pd.read_csv(tmp_path / "run" / "R_3.csv")
    np.testing.assert_allclose(r_trace["std_x"], 0.02)  # LS: the manufacturer's constant R
    # navigation-grade metrics: noise-free beams with a common bias put a constant error on z
    err = ekf["velocity_error"]
    assert err["mean"]["z"] == pytest.approx(0.011 / np.cos(np.deg2rad(20)), rel=1e-9)
    assert err["lowfreq_rmse"]["z"] == pytest.approx(err["mean"]["z"], rel=1e-9) and abs(err["mean"]["x"]) < 1e-9
    assert ekf["dr_position_error_final_m"] < 1.0 and ekf["nis_mean"] > 0
    # the oracle removes the bias exactly; the floor is the EKF fed the target itself
    assert ekf["oracle"]["velocity_rmse"]["norm"] < 1e-9 and ekf["oracle"]["dr_position_error_final_m"] < 1.0
    assert ekf["floor"]["ekf_rmse"]["v_north"] < ekf["ekf_rmse"]["v_north"]
    assert run.data.metrics["traj3/velocity_error_mean_z"] == pytest.approx(err["mean"]["z"])
    assert run.data.metrics["traj3/floor_ekf_rmse_v_north"] == pytest.approx(ekf["floor"]["ekf_rmse"]["v_north"])
    assert run.data.metrics["traj3/oracle_position_error_final_m"] == pytest.approx(ekf["oracle"]["position_error_final_m"])


def test_ls_run_on_akit_in_the_papers_setup_is_the_pipeline_of_before_the_dvls_clock(tmp_path, dvlprob, akit_root):
    """LS on A-KIT (nothing to train, so data.train=[1]) in the paper's setup: one clock
    (``data.dvl_time_offsets=none``), GT at its own point with its velocity as recorded and no
    innovation gate. Its error is the
    beam noise through (T^T T)^-1 T^T plus the bias on z (eq. (eqn:99)), and it is the pipeline of
    before the DVL's clock (issue 24) to the last digit: literals from the commit before it."""
    dvlprob("data=akit", f"data.root={akit_root}", "data.train=[1]", "data.dvl_time_offsets=none",
            "data.installation=configured", "data.gt_velocity=recorded", "ekf.gate_probability=null", "tracking=off")
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert set(metrics["trajectories"]) == {"12", "13"}
    assert metrics["dvl_time_offset"]["13"] == {"value": 0.0, "std": 0.0, "source": "none"}
    for m in metrics["trajectories"].values():
        assert m["ekf_rmse"]["v_north"] < 0.05 and m["position_error_final_m"] < 20
        r = m["velocity_rmse"]
        assert r["x"] == pytest.approx(0.02 / (np.sqrt(2) * np.sin(np.deg2rad(20))), rel=0.1)
        assert r["z"] == pytest.approx(np.hypot(0.011 / np.cos(np.deg2rad(20)), 0.01 / np.cos(np.deg2rad(20))), rel=0.1)
    got = {n: (m["ekf_rmse"]["v_north"], m["nis_mean"], m["velocity_rmse"]["x"], m["floor"]["ekf_rmse"]["v_east"],
               m["oracle"]["position_error_final_m"]) for n, m in metrics["trajectories"].items()}
    before = {"12": (0.017152755228762414, 9.164377473658423, 0.04211700242330795, 0.015478903579305843, 4.685272370734595),
              "13": (0.014319765738072024, 11.332691643919517, 0.04346606433819498, 0.009876109510287535, 3.3976197302787883)}
    for n in before:
        np.testing.assert_allclose(got[n], before[n], rtol=1e-12, atol=0)


def test_config_typo_is_an_error_before_work(tmp_path, dvlprob):
    sim = f"data.root={tmp_path}/sim"
    proc = dvlprob(sim, "dvl.biass=0.01", check=False)
    assert proc.returncode != 0 and "biass" in proc.stderr
    proc = dvlprob(sim, "dvl.bias=abc", check=False)
    assert proc.returncode != 0 and "dvl.bias" in proc.stderr
    proc = dvlprob(sim, "data.truth=lidar", check=False)
    assert proc.returncode != 0 and "truth" in proc.stderr
    assert not (tmp_path / "sim").exists()  # nothing was simulated


def test_bad_data_root_exits_with_a_clear_error(tmp_path, dvlprob):
    proc = dvlprob("data=akit", f"data.root={tmp_path}/nowhere", "tracking=off", check=False)
    assert proc.returncode == 2
    assert f"data.root: {tmp_path}/nowhere is not a folder" in proc.stdout + proc.stderr


def test_console_entry_point_starts_the_app():
    proc = subprocess.run([str(Path(sys.executable).parent / "dvlprob"), "--cfg", "job"], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "estimator:" in proc.stdout


@pytest.mark.parametrize("estimator,extra", [
    ("mogpr", ["estimator.trainer.iterations=5", "estimator.cache_rank=32"]),
    ("beamsnet", ["estimator.trainer.iterations=200", "estimator.trainer.lr=0.01", "estimator.trainer.patience=200"]),
    ("mogpr_sensor", ["estimator.trainer.optimizer=adam", "estimator.trainer.iterations=5", "estimator.cache_rank=32", "ekf.update=beams",
                      "dvl.missing_beam_prob=0.25", "dvl.outages=[[20,10]]"]),
])
def test_learned_estimators_run_end_to_end(tmp_path, dvlprob, estimator, extra):
    dvlprob(*SMALL_SIM, f"estimator={estimator}", *extra)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["estimator"] == estimator and metrics["train_seconds"] > 0
    training = metrics["training"]  # the fit's record: L-BFGS (the GPs' default) stops on 5 iterations, unconverged; Adam's is a budget
    if estimator == "beamsnet":  # its epochs (the budget's, early stopping off), nothing rejected
        assert training["optimizer"] == "adam" and training["iterations"] == 200 and training["rejected"] == 0
        assert training["fallback"] is None
    else:
        assert training["optimizer"] == ("lbfgs" if estimator == "mogpr" else "adam") and training["iterations"] == 5
        assert training["factorisations"] >= 5 and training["converged"] is (False if estimator == "mogpr" else None)
    assert {"load", "train", "predict", "filter", "oracle", "floor", "outputs"} <= set(metrics["timings"])
    assert all(s >= 0 for s in metrics["timings"].values())
    traj = metrics["trajectories"]["3"]
    assert set(traj["coverage_2sigma"]) == {"x", "y", "z"} and all(0 <= c <= 1 for c in traj["coverage_2sigma"].values())
    assert traj["velocity_rmse"]["norm"] < 0.2 and "ekf_rmse" in traj
    run = logged_metrics(tmp_path)
    assert run.data.metrics["traj3/coverage_2sigma_x"] == pytest.approx(traj["coverage_2sigma"]["x"])
    assert "model.pt" in {a.path for a in mlflow.MlflowClient().list_artifacts(run.info.run_id)}


def test_sparse_inference_end_to_end(tmp_path, dvlprob):
    """estimator.inference=sparse trains SGPR on the given inducing points; the resolved choice is in
    metrics.json and the MLflow tags, with the terms kept (a constant beam error here: none);
    an unknown inference is exit 2 naming the key."""
    dvlprob(*SMALL_SIM, "estimator=mogpr_sensor", "estimator.inference=sparse", "estimator.inducing=16",
            "estimator.trainer.iterations=5", "ekf.enabled=false")
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["model"] == {"inference": "sgpr", "n_train": 120, "inducing": 16, "kernels_kept": []}
    assert metrics["trajectories"]["3"]["velocity_rmse"]["norm"] < 0.1
    assert logged_metrics(tmp_path).data.tags["model_inference"] == "sgpr"
    proc = dvlprob(*SMALL_SIM, "estimator=mogpr", "estimator.inference=nystrom", "tracking=off", check=False)
    assert proc.returncode == 2 and "estimator.inference" in proc.stdout + proc.stderr


def test_gauss_markov_error_model_end_to_end(tmp_path, dvlprob):
    """LS's noise is white but it passes the common beam bias into z (eq. (eqn:99)): the
    cross-validated Gauss-Markov model finds x and y white and z strongly correlated (a bias is
    the extreme of correlation), and R is inflated by exactly its factor."""
    longer = [*SMALL_SIM, "data.sim.duration_s=200", "data.sim.gt_samples=200"]
    dvlprob(*longer, "error_model=gauss_markov", "error_model.folds=2", "estimator.covariance=propagated",
            "dvl.bias=0.011", "tracking=off")
    r = pd.read_csv(tmp_path / "run" / "R_3.csv")
    gm = json.loads((tmp_path / "run" / "metrics.json").read_text())["gauss_markov"]
    assert abs(gm["phi"]["x"]) < 0.2 and abs(gm["phi"]["y"]) < 0.2 and gm["phi"]["z"] > 0.5, gm["phi"]
    ls_sd = 0.02 / (np.sqrt(2) * np.sin(np.deg2rad(20)))  # propagated LS std on x, eq. (eqn:99)
    assert gm["inflation"]["x"] == pytest.approx((r["std_x"].iloc[0] / ls_sd) ** 2, rel=1e-6)
    proc = dvlprob(*SMALL_SIM, "error_model=gauss_markov", "error_model.folds=5", "tracking=off", check=False)
    assert proc.returncode == 2 and "error_model.folds" in proc.stdout + proc.stderr


def test_self_calibrating_ls_with_aiding_and_smoother_end_to_end(tmp_path, dvlprob):
    """``estimator=ls_selfcal`` with depth and position fixes and the RTS smoother: the DVL states'
    estimates, std and truth (the simulated eq. (eqn:7) error; the simulated DVL file has no error
    of its own) in metrics.json, per ping in ekf_N.csv and in MLflow; the smoothed solution in
    smoothed_N.csv and its scores beside the forward ones; the oracle's filter has no DVL state."""
    dvlprob(*SMALL_SIM, "estimator=ls_selfcal", "dvl.scale_factor=0.01", "ekf.aiding=[depth,position_fix]",
            "ekf.smoother=rts")
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())["trajectories"]["3"]
    cal = m["dvl_calibration"]
    assert set(cal) == {"scale_factor", "beam_bias"}
    s = cal["scale_factor"]
    assert s["truth_configured"] == 0.01 and abs(s["truth_recorded_dvl"]) < 1e-9 and s["truth"] == pytest.approx(0.01)
    assert 0 < s["std"] < 0.01 and abs(s["value"] - s["truth"]) < 3 * s["std"]
    assert cal["beam_bias"]["truth"] == {str(i): 0.011 for i in range(1, 5)} and set(cal["beam_bias"]["std"]) == set("1234")
    assert set(m["smoothed"]) == {"ekf_rmse", "position_rmse_m", "position_error_final_m"}
    assert m["position_rmse_m"] > 0 and m["ekf_measurements"]["position_fix"] == 6 and "smoothed" in m["oracle"]
    ekf = pd.read_csv(tmp_path / "run" / "ekf_3.csv")
    assert ekf["scale_factor"].iloc[-1] == pytest.approx(s["value"]) and ekf["P_scale_factor"].iloc[-1] == pytest.approx(s["std"])
    assert {"beam_bias_4", "P_beam_bias_4", "P_p_north_m"} <= set(ekf.columns)
    smoothed = pd.read_csv(tmp_path / "run" / "smoothed_3.csv")
    assert len(smoothed) == len(ekf) and (smoothed["P_v_north"] <= ekf["P_v_north"] + 1e-12).all()
    run = logged_metrics(tmp_path)
    assert run.data.metrics["traj3/dvl_calibration_scale_factor_value"] == pytest.approx(s["value"])
    assert run.data.metrics["traj3/smoothed_ekf_rmse_v_north"] == pytest.approx(m["smoothed"]["ekf_rmse"]["v_north"])
    assert {"ekf/smoothed_3.csv", "ekf/ekf_3.csv"} <= {a.path for a in mlflow.MlflowClient().list_artifacts(run.info.run_id, "ekf")}
