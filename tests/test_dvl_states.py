"""DVL error states, depth and position aiding, and the smoother over the INS/DVL filter, on
simulated missions whose errors are known: consistency over seeds against the chi-square band,
the aids against their noise, and config errors that name their key before any work."""

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from dvlprob.config import SimConfig
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix, simulate_beams
from dvlprob.estimators import LeastSquares
from tests.filters import scored
from dvlprob.metrics import NAV_KEYS
from dvlprob.nav import aiding
from dvlprob.nav.measurements import DVLMount, beam_updates
from dvlprob.nav.mission import gt_epochs
from dvlprob.nav.smoother import smooth
from tests.conftest import SMALL_SIM, run_app
from tests.test_ekf import MATCHED

SEEDS = range(20)
#: The simulated DVL errors: a 1% scale factor, the DVL turned 1 deg in yaw from its configured
#: (zero) mounting, per-beam biases of +-0.01 m/s; as the filter's DVL states [s, phi, beta].
SCALE, YAW_DEG, BEAM_BIAS = 0.01, 1.0, np.array([0.01, -0.01, -0.01, 0.01])
TRUTH = np.r_[SCALE, np.deg2rad([0.0, 0.0, YAW_DEG]), BEAM_BIAS]
CALIBRATING = dataclasses.replace(MATCHED, dvl_states=["scale_factor", "misalignment", "beam_bias"], update="beams",
                                  aiding=["depth"], smoother="rts")
LS = LeastSquares(covariance="propagated", beam_noise_std=0.02)


def run(seed: int, cfg=CALIBRATING, sim=SimConfig()):
    """One simulated mission (turns, speed and depth changes) through the filter of ``cfg``."""
    traj = simulate_trajectory(12, dataclasses.replace(sim, seed=seed, mounting_deg=[0.0, 0.0, YAW_DEG]))
    beams = simulate_beams(traj.dvl.v, BEAM_BIAS, SCALE, 0.02, np.random.default_rng([7, seed]))
    aids = aiding.simulate(traj.gt, gt_epochs(traj, traj.dvl.t), cfg, np.random.default_rng([3, seed]))
    return traj, *scored(traj, beam_updates(*LS.predict_beams(beams), janus_matrix(), DVLMount()), cfg, aids)


@pytest.fixture(scope="module")
def runs():
    return [run(seed) for seed in SEEDS]


def dvl_block(res) -> np.ndarray:
    """The DVL states' indices in the layout, in TRUTH's order."""
    L = res.layout
    return np.concatenate([np.arange(L[k].start, L[k].stop) for k in ("scale_factor", "misalignment", "beam_bias")])


def test_online_dvl_states_are_consistent_over_seeds(runs):
    """Every seed's final DVL states within 3 sigma of the truth, and their NEES, averaged over the
    seeds, inside its 95% chi-square band."""
    nees = []
    for _, res, _ in runs:
        idx = dvl_block(res)
        e, P = res.dvl[-1] - TRUTH, res.P[-1][np.ix_(idx, idx)]
        assert (np.abs(e) < 3 * np.sqrt(np.diag(P))).all(), (e, np.sqrt(np.diag(P)))
        nees.append(e @ np.linalg.solve(P, e))
    lo, hi = chi2.ppf([0.025, 0.975], len(TRUTH) * len(runs)) / len(runs)
    assert lo < np.mean(nees) < hi, (np.mean(nees), (lo, hi))


def test_smoothing_helps_every_velocity_and_attitude_state(runs):
    """Averaged over the seeds the smoothed RMSE is at most the forward one on every velocity and
    attitude state (measured: 0.4x on velocity, 0.6x on roll and pitch, 0.99x on yaw), and the
    smoothed covariance is at most the filtered one at every epoch (PSD difference)."""
    forward = np.mean([[m["ekf_rmse"][k] for k in NAV_KEYS] for _, _, m in runs], axis=0)
    smoothed = np.mean([[m["smoothed"]["ekf_rmse"][k] for k in NAV_KEYS] for _, _, m in runs], axis=0)
    assert (smoothed <= forward).all(), (smoothed, forward)
    _, res, _ = runs[0]
    P_s = smooth(res).P
    assert min(np.linalg.eigvalsh(P - Q).min() for P, Q in zip(res.P, P_s)) > -1e-15


def test_position_fixes_every_second_hold_the_position_at_their_noise():
    """Fixes of 0.1 m every second: the horizontal position error stays at or below the fix noise
    (RMSE over the run), and a depth sensor of 0.05 m holds the depth error below it."""
    cfg = dataclasses.replace(MATCHED, aiding=["depth", "position_fix"], fix_interval_s=1.0, fix_std_m=0.1)
    traj, res, m = run(0, cfg, SimConfig(duration_s=120.0, gt_samples=120))
    assert m["ekf_measurements"]["position_fix"] == m["ekf_measurements"]["depth"] == len(res.t)
    assert m["position_rmse_m"] < cfg.fix_std_m, m["position_rmse_m"]
    depth_error = -res.pos[:, 2] + traj.gt.alt[gt_epochs(traj, res.t)]
    assert np.sqrt(np.mean(depth_error**2)) < cfg.depth_std_m
    sparse = scored(traj, beam_updates(*LS.predict_beams(simulate_beams(traj.dvl.v, 0.0, 0.0, 0.02,
                                                                          np.random.default_rng(1))), janus_matrix(),
                                         DVLMount()), dataclasses.replace(cfg, fix_interval_s=10.0),
                      aiding.simulate(traj.gt, gt_epochs(traj, traj.dvl.t), dataclasses.replace(cfg, fix_interval_s=10.0),
                                      np.random.default_rng(2)))[1]
    assert sparse["ekf_measurements"]["position_fix"] == 12  # one per 10 s from the first epoch


@pytest.mark.parametrize("override,key", [
    ("ekf.dvl_states=[beam_bias]", "ekf.dvl_states: beam_bias needs ekf.update=beams"),
    ("ekf.dvl_states=[scale_factor,heading]", "ekf.dvl_states: unknown 'heading'"),
    ("ekf.aiding=[lbl]", "ekf.aiding: unknown 'lbl'"),
    ("ekf.p0_scale_factor=-0.01", "ekf.p0_scale_factor must be >= 0"),
    ("ekf.update=foo", "ekf.update: unknown 'foo'"),
    ("ekf.smoother=ukf", "ekf.smoother: unknown 'ukf'"),
    ("dvl.beam_scale=[0.01,0.01]", "dvl.beam_scale must have 4 values"),
    ("dvl.beam_scale=[-1,0,0,0]", "dvl.beam_scale: each beam's scale error must be > -1"),
    ("dvl.true_mounting_deg=[0,1]", "dvl.true_mounting_deg must have 3 values"),
    ("dvl.noise_speed_coeff=-0.01", "dvl.noise_speed_coeff must be >= 0"),
    ("data.labels.aiding=[gps]", "data.labels.aiding: unknown 'gps'"),
    ("data.labels.source=survey", "data.labels.source: unknown 'survey'"),
    ("data.labels.dvl_states=[heading]", "data.labels.dvl_states: unknown 'heading'"),
])
def test_config_errors_name_their_key_before_any_work(tmp_path, override, key):
    """Exit 2 with the key named, before data is simulated or a model trained (an exact MOGPR
    here, which would take minutes to train before the old check of ekf.update)."""
    proc = run_app(*SMALL_SIM, f"data.root={tmp_path}/sim", f"cache_dir={tmp_path}/cache", "estimator=mogpr",
                   f"hydra.run.dir={tmp_path}/run", "tracking=off", override)
    assert proc.returncode == 2 and key in proc.stdout + proc.stderr, proc.stdout + proc.stderr
    assert not (tmp_path / "sim").exists() and not (tmp_path / "cache").exists()
