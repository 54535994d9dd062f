"""The real DVL's own error (issue 26): its fitted corrections on known errors, LS calibrated on
the simulator against the oracle, the calibration cache, and the real_dvl experiment on A-KIT
judged against GT, with its report."""

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from dvlprob.calibration import calibrate
from dvlprob.config import SimConfig
from dvlprob.calibration.correction import fit_correction
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix, simulate_beams
from dvlprob.estimators import CalibratedLeastSquares, LeastSquares
from dvlprob.rotations import rotvec_to_dcm
from tests.conftest import run_app

#: A DVL reading 0.5% high and turned 0.3 deg in yaw, 0.1 deg in pitch (delta of C = exp(-[delta x])).
SCALE, DELTA_DEG = 0.005, np.array([0.0, 0.1, 0.3])


def motion(n: int, seed: int = 0) -> np.ndarray:
    """Body velocities of a turning, speed-changing vehicle (n, 3) [m/s]: forward 1-2.5, lateral
    and vertical small, as A-KIT's."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(1.0, 2.5, n), rng.normal(0.0, 0.1, n), rng.normal(0.0, 0.05, n)])


def test_the_corrections_recover_a_known_error_and_invert_it_exactly():
    """v = (1 + s) C u + noise: ``mounting`` finds s and delta within 3 standard errors (and the
    standard errors within a factor 2 of the spread over 40 noise draws), ``linear`` finds M and c;
    each correction inverts its own model to rounding; a 3 m/s spike is left out, not fitted."""
    u = motion(2000)
    M = (1 + SCALE) * rotvec_to_dcm(-np.deg2rad(DELTA_DEG))
    fits = []
    for seed in range(40):
        v = u @ M.T + np.random.default_rng([1, seed]).normal(0.0, 0.01, u.shape)
        fits.append(fit_correction([v[:1000], v[1000:]], [u[:1000], u[1000:]], "mounting"))
    values = np.array([[f.parameters[k]["value"] for k in f.parameters] for f in fits])
    stds = np.array([[f.parameters[k]["std"] for k in f.parameters] for f in fits])
    truth = np.r_[SCALE, DELTA_DEG]
    assert (np.abs(values[0] - truth) < 3 * stds[0]).all(), (values[0], stds[0])
    spread = values.std(0)
    assert (stds.mean(0) < 2 * spread).all() and (stds.mean(0) > spread / 2).all(), (stds.mean(0), spread)
    np.testing.assert_allclose(fits[0].correct(u @ fits[0].M.T), u, atol=1e-12)
    assert fits[0].good  # SDs below 0.1% and 0.1 deg: a good calibration by the Delph INS criterion

    A, c = np.eye(3) + np.array([[0.004, -0.002, 0.01], [0.003, 0.001, 0.0], [0.0, 0.002, -0.01]]), np.r_[0.0, 0.004, -0.002]
    v = u @ A.T + c + np.random.default_rng(2).normal(0.0, 0.01, u.shape)
    v[500, 0] += 3.0
    linear = fit_correction([v], [u], "linear")
    np.testing.assert_allclose(linear.M, A, atol=5e-3)
    np.testing.assert_allclose(linear.c, c, atol=2e-3)
    assert linear.rejected >= 1 and linear.good is None
    np.testing.assert_allclose(linear.correct(u @ linear.M.T + linear.c), u, atol=1e-12)


def test_ls_calibrated_removes_a_simulated_scale_and_misalignment_as_the_oracle_does(tmp_path):
    """Beams of a DVL with a 0.5% scale factor, turned as SCALE and DELTA_DEG, noise 0.02 m/s: LS
    calibrated on one set of such pings is as accurate as the oracle that knows the error (within
    2% of its RMSE); on noise-free beams its systematic error is below a tenth of LS's; its R is
    LS's honest R through the correction; its beam-level output against ``beam_matrix`` gives the
    same velocity by LS; it round-trips."""
    T = janus_matrix()
    C_rel = rotvec_to_dcm(-np.deg2rad(DELTA_DEG))

    def beams(u, seed, noise=0.02):
        return simulate_beams(u, 0.0, SCALE, noise, np.random.default_rng(seed), T, C_rel=C_rel)

    train, test = motion(3000, 1), motion(1000, 2)
    est = CalibratedLeastSquares(beam_noise_std=0.02).fit(beams(train, 3), train)
    b = beams(test, 4)
    v, cov = est.predict(b)
    rmse = lambda x: float(np.sqrt(np.mean((x - test) ** 2)))  # noqa: E731
    known = np.linalg.lstsq(T @ C_rel, (b / (1 + SCALE)).T, rcond=None)[0].T  # the oracle's solution
    assert rmse(v) < 1.02 * rmse(known), (rmse(v), rmse(known))
    exact = beams(test, 4, noise=0.0)
    assert rmse(est.predict(exact)[0]) < 0.1 * rmse(LeastSquares().predict(exact)[0])
    M_inv = np.linalg.inv(est.M)
    np.testing.assert_allclose(cov[0], M_inv @ (0.02**2 * np.linalg.inv(T.T @ T)) @ M_inv.T, rtol=1e-12)
    z, _ = est.predict_beams(b)
    np.testing.assert_allclose(np.linalg.lstsq(est.beam_matrix, z.T, rcond=None)[0].T, v, atol=1e-12)
    est.save(tmp_path / "ls.pt")
    loaded = CalibratedLeastSquares(beam_noise_std=0.02).load(tmp_path / "ls.pt")
    np.testing.assert_allclose(loaded.predict(b)[0], v, rtol=1e-14)
    assert loaded.describe() == est.describe() and est.describe()["kind"] == "mounting"


def test_a_calibration_is_cached_by_what_it_was_fitted_on(tmp_path):
    """The same trajectories read back the same calibration from the cache (its table and JSON
    equal); a changed DVL sample is another calibration; so is fitting without the offsets."""
    missions = [simulate_trajectory(n, SimConfig(duration_s=120.0, gt_samples=120, dvl_time_offset_s=0.5))
                for n in (1, 2)]
    first = calibrate.cached_calibration(str(tmp_path), missions)
    again = calibrate.cached_calibration(str(tmp_path), missions)
    assert again.table() == first.table() and again.as_json() == first.as_json()
    assert again.as_json() == calibrate.calibrate(missions).as_json()
    v = missions[0].dvl.v.copy()
    v[10, 0] += 0.01
    changed = [dataclasses.replace(missions[0], dvl=dataclasses.replace(missions[0].dvl, v=v)), missions[1]]
    calibrate.cached_calibration(str(tmp_path), changed)
    calibrate.cached_calibration(str(tmp_path), missions, time_offsets=False)
    assert len(list((tmp_path / "calibration").glob("*.json"))) == 3


@pytest.mark.slow
def test_the_real_dvl_experiment_judges_against_gt_and_reports_the_corrected_floor(tmp_path, akit_root, store):
    """``+experiment=real_dvl`` (in this process), LS with its honest R,
    LS calibrated against GT and MOGPRSensor on GT labels, trained on 1 and 2 (1 fails the IMU checks, which GT labels do not
    need), tested on 12: every per-ping score is against GT at the DVL (the file of the pings
    holds both, and its RMSE is the metric; with no simulated error the oracle is LS itself); the
    calibration removes most of the DVL's mean cross-track error (+0.0075 m/s on 12: about 0.2
    deg of yaw) and improves v_N, and the learned model is as good (within 5%); LS's filter is consistent (NIS); the floor of the DVL corrected by the linear fit beats the floor
    on v_N and v_E; the report has both floors and the figure of the error by speed."""
    proc = run_app("-m", "+experiment=real_dvl", "estimator=ls_honest,ls_calibrated,mogpr_sensor_gt",
                   "data.train=[1,2]", "data.test=[12]", f"data.root={akit_root}", f"tracking.uri={store}",
                   f"tracking.artifact_root={tmp_path}/artifacts", f"hydra.sweep.dir={tmp_path}/sweep",
                   f"cache_dir={tmp_path}/cache", "figures=false")
    assert proc.returncode == 0, proc.stderr
    runs = {json.loads((f / "metrics.json").read_text())["estimator"]: (f, json.loads((f / "metrics.json").read_text()))
            for f in (tmp_path / "sweep").glob("[0-9]")}
    honest, calibrated = (runs[k][1]["trajectories"]["12"] for k in ("ls", "ls_calibrated"))
    pings = pd.read_csv(runs["ls"][0] / "pings_12.csv")
    error = np.stack([pings[f"v_{a}"] - pings[f"reference_{a}"] for a in "xyz"], 1)
    np.testing.assert_allclose(np.sqrt(np.nanmean(error**2, 0)), [honest["velocity_rmse"][a] for a in "xyz"], rtol=1e-12)
    assert honest["oracle"]["velocity_rmse"] == pytest.approx(honest["velocity_rmse"], rel=1e-12)
    assert runs["ls_calibrated"][1]["labels"]["trajectories"] == [1, 2]
    mean_y = [m["velocity_error"]["mean"]["y"] for m in (honest, calibrated)]
    assert mean_y[0] > 0.005 and abs(mean_y[1]) < 0.5 * mean_y[0], mean_y
    assert calibrated["ekf_rmse"]["v_north"] < honest["ekf_rmse"]["v_north"]
    learned = runs["mogpr_sensor"][1]["trajectories"]["12"]  # measured v_N 0.0159 against 0.0156 and 0.0172
    assert learned["ekf_rmse"]["v_north"] < min(honest["ekf_rmse"]["v_north"], 1.05 * calibrated["ekf_rmse"]["v_north"])
    assert honest["nis_mean"] < 4.5  # consistent with the clock offsets; 9.2 without (test_app.py)
    for k in ("v_north", "v_east"):
        assert honest["floor_corrected"]["ekf_rmse"][k] < honest["floor"]["ekf_rmse"][k]
    text = report_write(store, tmp_path / "report")
    assert "*floor (corrected DVL)*" in text and "LS calibrated (GT labels)" in text and "against GT" in text
    assert (tmp_path / "report" / "error_vs_speed_traj12.png").stat().st_size > 1000


def report_write(uri: str, out) -> str:
    from dvlprob import report

    return report.write(uri, "real_dvl", out).read_text()
