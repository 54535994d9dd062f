"""The DVL error scenarios on the beams and in the oracle, and the self-supervised labels
(``data.truth=smoothed``, issue 19)."""

import dataclasses
import io
import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dvlprob import labels
from dvlprob.beams import synthesize_beams
from dvlprob.build import beam_error, beam_source, build_estimator, labeller
from dvlprob.config import Config, DataConfig, DVLConfig, LabelsConfig, LSConfig, SimConfig
from dvlprob.data.sim import config_key, simulate_trajectory
from dvlprob.data.trajectory import DVLData
from dvlprob.dvl import janus_matrix, relative_mounting, simulate_beams
from dvlprob.estimators import MOGPRSensor
from dvlprob.estimators.oracle import OracleLS
from tests.conftest import SMALL_SIM, run_app

BIAS, SCALE = 0.011, 0.01
BEAM_SCALE = np.array([0.006, -0.002, 0.004, -0.008])


@pytest.fixture(scope="module")
def velocities() -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.column_stack([rng.uniform(1.0, 2.5, 50), rng.normal(0, 0.3, 50), rng.normal(0, 0.05, 50)])


def test_each_scenario_changes_the_beams_as_specified(velocities):
    """Noise-free beams against their closed forms: eq. (eqn:7) alone; a DVL frame turned by 1 deg
    of yaw sees a forward velocity at -1 deg (the velocity rotated by R_z(1 deg)^T); per-beam
    scales multiply each beam; speed-dependent noise scales the same draws by sigma + c |v|."""
    v, T = velocities, janus_matrix()
    rng = np.random.default_rng(1)
    base = simulate_beams(v, BIAS, SCALE, 0.0, rng, T)
    assert np.abs(base - ((1 + SCALE) * v @ T.T + BIAS)).max() < 1e-15
    C = relative_mounting([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    a = np.deg2rad(1.0)
    Rz_T = np.array([[np.cos(a), np.sin(a), 0.0], [-np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    assert np.abs(C @ [1.0, 0.0, 0.0] - [np.cos(a), -np.sin(a), 0.0]).max() < 1e-15
    turned = simulate_beams(v, BIAS, SCALE, 0.0, rng, T, C_rel=C)
    assert np.abs(turned - ((1 + SCALE) * v @ Rz_T.T @ T.T + BIAS)).max() < 1e-14
    assert np.abs(relative_mounting([0.0, 0.0, 1.0], [0.0, 0.0, 1.0]) - np.eye(3)).max() < 1e-15  # configured right
    scaled = simulate_beams(v, BIAS, SCALE, 0.0, rng, T, beam_scale=BEAM_SCALE)
    assert np.abs(scaled - ((1 + BEAM_SCALE) * (1 + SCALE) * (v @ T.T) + BIAS)).max() < 1e-15
    c, n = 0.01, np.random.default_rng(5).standard_normal((len(v), 4))
    noisy = simulate_beams(v, BIAS, SCALE, 0.02, np.random.default_rng(5), T, noise_speed_coeff=c)
    assert np.abs(noisy - base - (0.02 + c * np.linalg.norm(v, axis=1, keepdims=True)) * n).max() < 1e-15


def test_the_oracle_removes_every_scenario_error(velocities):
    """With all three scenarios at once, on noise-free beams the oracle returns the velocity and
    beams T C_rel v exactly; its covariance is the sandwich M Sigma M^T of its weighted LS map M
    under the true beam noise (sigma + c |v|) / ((1 + s)(1 + k_i)), the weights' optimum."""
    v, c = velocities, 0.01
    dvl = DVLConfig(bias=BIAS, scale_factor=SCALE, noise_std=0.0, true_mounting_deg=[0.3, -0.2, 1.0],
                    beam_scale=list(BEAM_SCALE), noise_speed_coeff=c)
    C = relative_mounting(dvl.true_mounting_deg, dvl.mounting_deg)
    beams = simulate_beams(v, BIAS, SCALE, 0.0, np.random.default_rng(0), janus_matrix(), C, BEAM_SCALE)  # no noise
    oracle = OracleLS(beam_error(dvl))
    v_hat, cov = oracle.predict(beams)
    assert np.abs(v_hat - v).max() < 1e-12
    corrected, variance = oracle.predict_beams(beams)
    assert np.abs(corrected - v @ oracle.beam_matrix.T).max() < 1e-12
    noisy = dataclasses.replace(dvl, noise_std=0.02)
    v_hat, cov = OracleLS(beam_error(noisy)).predict(beams)
    A = janus_matrix() @ C
    for j in (0, 17):
        std = (0.02 + c * np.linalg.norm(v[j])) / ((1 + SCALE) * (1 + BEAM_SCALE))
        W = np.diag(1 / std**2)
        M = np.linalg.solve(A.T @ W @ A, A.T @ W)
        assert np.allclose(cov[j], M @ np.diag(std**2) @ M.T, rtol=1e-9, atol=0)
        assert np.allclose(OracleLS(beam_error(noisy)).predict_beams(beams)[1][j], std**2, rtol=1e-9)


def small_config(**dvl) -> Config:
    return Config(data=DataConfig(name="sim", root="unused"), estimator=vars(LSConfig()), dvl=DVLConfig(**dvl))


def test_a_flagged_trajectory_is_left_out_unless_listed_and_the_log_says_so(caplog):
    """check-data flags a trajectory whose DVL disagrees with GT (0.1 m/s noise on its file): left
    out of the labelled set with its flag in the log; listed in data.labels.include_flagged, it
    is labelled and the log says it was on purpose; with none left the error names the key."""
    sim = SimConfig(duration_s=60.0, gt_samples=60)
    good, bad = simulate_trajectory(1, sim), simulate_trajectory(2, sim)
    rng = np.random.default_rng(0)
    bad = dataclasses.replace(bad, dvl=DVLData(bad.dvl.t, bad.dvl.v + 0.1 * rng.standard_normal(bad.dvl.v.shape)))
    cfg = small_config()
    with caplog.at_level(logging.INFO, logger="dvlprob.labels"):
        used, left_out = labels.select([good, bad], labeller(cfg))
    assert [t.number for t in used] == [1] and list(left_out) == [2] and "DVL-GT velocity RMS" in left_out[2][0]
    assert "trajectory 2 left out of the set with smoothed labels" in caplog.text
    assert "smoothed labels from trajectories [1]" in caplog.text
    cfg.data.labels = LabelsConfig(include_flagged=[2])
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="dvlprob.labels"):
        used, left_out = labels.select([good, bad], labeller(cfg))
    assert [t.number for t in used] == [1, 2] and not left_out and "labelled on purpose" in caplog.text
    cfg.data.labels = LabelsConfig()
    with pytest.raises(ValueError, match="data.labels.include_flagged"):
        labels.select([bad], labeller(cfg))


def test_smoothed_labels_on_the_simulator_recover_a_scale_factor_and_a_misalignment():
    """1% scale factor and 1 deg of mounting yaw on 3 simulated missions of 250 s: the smoothed
    labels' mean error is below 0.1 x raw LS's on every axis (measured 0.064, 0.065, 0.003), and
    MOGPRSensor trained on them (``linear_mean=mounting``: eq. (eqn:7) with the misalignment)
    finds the scale factor within 3 standard errors. Its GLS slopes along v_x are
    ``s b_ix + (phi x b_i)_x``; over the four Janus beams the misalignment part of
    ``slope_i / b_ix`` averages to zero for any phi, so their mean is s (measured 0.0108), with a
    standard error at most the per-beam one (0.0011)."""
    cfg = small_config(scale_factor=SCALE, true_mounting_deg=[0.0, 0.0, 1.0])
    trajs = [simulate_trajectory(n, SimConfig(duration_s=250.0, gt_samples=250)) for n in (1, 2, 3)]
    how = labeller(cfg)
    pairs = [synthesize_beams(t, beam_source(cfg)) for t in trajs]
    velocity = [labels.smoothed_velocity(t, b, how) for t, (b, _, _) in zip(trajs, pairs)]
    quality = labels.label_quality(trajs, velocity, [b for b, _, _ in pairs], how)
    for axis in "xyz":
        assert abs(quality["mean"][axis]) < 0.1 * abs(quality["raw_ls"]["mean"][axis]), quality
    beams, v = np.concatenate([b for b, _, _ in pairs]), np.concatenate(velocity)
    ok = np.isfinite(v).all(1)
    est = MOGPRSensor(cache_rank=0, linear_mean="mounting").fit(beams[ok], v[ok])
    T, cache = janus_matrix(), est.cache
    slope = cache.mean_A[:, 0] * est.y_std / est.x_std[0]  # d(beam residual)/d(v_x)
    se = np.sqrt(cache.basis_Minv[:, 0, 0]) * est.y_std / est.x_std[0]
    s_hat, s_se = np.mean(slope / T[:, 0]), np.max(se / np.abs(T[:, 0]))
    assert abs(s_hat - SCALE) < 3 * s_se and s_se < 2e-3, (s_hat, s_se)
    assert np.ptp(slope / T[:, 0]) > 10 * s_se  # the misalignment is in the slopes, not in the kernel


def test_smoothed_labels_equal_to_the_truth_give_the_truth_trained_model(tmp_path, sim_root, monkeypatch):
    """The same code path: a MOGPRSensor trained on 'smoothed' labels that are the truth predicts
    exactly as the one trained on the truth (data.truth=dvl); the labels' error against GT is then
    zero (to the 1e-12 of the simulator's files). GT labels (``data.labels.source=gt``) give the
    same model to rounding. Unpatched, the run logs which trajectories were labelled and how well,
    and a second run reads the labels from the cache."""
    common = [*SMALL_SIM, f"data.root={sim_root}", "estimator=mogpr_sensor", "estimator.trainer.iterations=10",
              "tracking=off", "figures=false", "ekf.enabled=false"]

    def run(name, *extra):
        proc = run_app(*common, f"cache_dir={tmp_path}/cache_{name}", f"hydra.run.dir={tmp_path}/{name}", *extra)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return json.loads((tmp_path / name / "metrics.json").read_text()), (tmp_path / name / "R_3.csv").read_text()

    truth_metrics, truth_r = run("truth")
    monkeypatch.setattr(labels, "smoothed_velocity", lambda traj, beams, how: traj.dvl.v)
    same_metrics, same_r = run("same", "data.truth=smoothed")
    # the same training, so the same model to the last bits that BLAS's threaded reductions vary in
    np.testing.assert_allclose(pd.read_csv(io.StringIO(same_r)).to_numpy(), pd.read_csv(io.StringIO(truth_r)).to_numpy(),
                               rtol=1e-12, atol=0)
    assert same_metrics["trajectories"]["3"]["velocity_rmse"] == pytest.approx(
        truth_metrics["trajectories"]["3"]["velocity_rmse"], rel=1e-12)
    assert max(same_metrics["labels"]["rmse"].values()) < 1e-9 and same_metrics["labels"]["trajectories"] == [1, 2]
    monkeypatch.undo()
    gt, _ = run("gt", "data.truth=smoothed", "data.labels.source=gt")  # GT at the DVL: the simulator's DVL file
    assert max(gt["labels"]["rmse"].values()) == 0.0
    assert np.isclose(gt["trajectories"]["3"]["velocity_rmse"]["norm"], truth_metrics["trajectories"]["3"]["velocity_rmse"]["norm"],
                      rtol=1e-6, atol=0)
    smoothed, _ = run("smoothed", "data.truth=smoothed")
    assert 0 < max(smoothed["labels"]["rmse"].values()) < 0.05 and smoothed["labels"]["left_out"] == {}
    assert len(list((tmp_path / "cache_smoothed" / "labels").glob("*.npz"))) == 1
    again, _ = run("smoothed", "data.truth=smoothed", "estimator.trainer.iterations=11")  # a new model, cached labels
    assert again["labels"] == smoothed["labels"]


def test_a_straight_mission_and_keys_from_before_the_scenarios():
    """``data.sim.straight`` flies the listed missions as one leg at constant speed and heading; the
    scenario keys at their neutral values leave the keys of results, models and simulated missions
    as they were before them, and estimators as plug-ins (their ``_target_``) leave them too."""
    sim = SimConfig(duration_s=200.0, gt_samples=200, straight=[2])
    straight, other = simulate_trajectory(2, sim), simulate_trajectory(3, sim)
    assert np.ptp(straight.gt.v_body[:, 0]) < 1e-9 and np.ptp(straight.gt.euler[:, 2]) < 1e-9
    assert np.ptp(other.gt.v_body[:, 0]) > 0.1 or np.ptp(other.gt.euler[:, 2]) > 0.1
    assert config_key(SimConfig()) == "47e6387a80"
    from omegaconf import OmegaConf

    from dvlprob import config
    from dvlprob.config.registry import composed
    from dvlprob.run import cache

    keys, models = [], []
    ungated = "ekf.gate_probability=null"  # the filter before issue 25
    one_clock = ["data=akit", "data.root=../shared/data/A-KIT",  # the root as given, whatever DVLPROB_DATA is
                 "data.dvl_time_offsets=none", "data.installation=configured", ungated,  # GT and the DVL before
                 "data.gt_velocity=recorded"]  # issues 24 and 26
    adam = ["estimator.trainer.optimizer=adam", "estimator.trainer.iterations=50"]  # the GPs' fit before issue 31
    for overrides in (["data=sim", ungated], [*one_clock, "estimator=mogpr_sensor", *adam, "dvl.scale_factor=0.01"],
                      [*one_clock, "estimator=mogpr_sensor_smoothed", *adam, "data.labels.include_flagged=[2,3,10]"],
                      [*one_clock, "estimator=beamsnet", "+dropout=p25"]):
        node = composed(overrides)
        params = OmegaConf.to_container(node, resolve=True)
        keys.append(cache.result_key(params, 1))
        # a root that resolves to itself anywhere, so that the model keys do not depend on the checkout
        models.append(cache.model_key(params, Path("/data/A-KIT"), build_estimator(config.load(node))))
    # result keys from the commit before issue 19, model keys from the one before issue 23
    assert keys == ["8a911f136ed1d155", "607999eeb676a6b9", "34c835bf9245cad4", "a751cdf4cf5b29ff"]
    assert models == ["84a7f524bc2fca8c", "e5dd3460ba2c18f6", "74c89bb5d9d9fa83", "76d569020adc6258"]
