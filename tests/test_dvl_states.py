"""DVL error states, depth and position aiding, and the smoother over the INS/DVL filter, on
simulated missions whose errors are known: consistency over seeds against the chi-square band,
the aids against their noise, and config errors that name their key before any work."""

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from dvlprob.calibrate import PARAMETERS, calibrate_offset
from dvlprob.config import SimConfig
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix, simulate_beams
from dvlprob.estimators import LeastSquares
from tests.filters import scored
from dvlprob.metrics import NAV_KEYS
from dvlprob.nav import aiding
from dvlprob.nav.measurements import DVLMount, beam_updates
from dvlprob.nav.smoother import smooth

from tests.test_ekf import MATCHED

#: One xdist worker runs this module, so that the seeds' runs (a module fixture) are made once.
pytestmark = pytest.mark.xdist_group("dvl_states")

SEEDS = range(12)
#: The simulated DVL errors: a 1% scale factor, the DVL turned 1 deg in yaw from its configured
#: (zero) mounting, per-beam biases of +-0.01 m/s and its clock 0.7 s behind (the sample stamped
#: t measures at t + 0.7 s); as the filter's DVL states [s, phi, beta, d].
SCALE, YAW_DEG, BEAM_BIAS, OFFSET = 0.01, 1.0, np.array([0.01, -0.01, -0.01, 0.01]), 0.7
TRUTH = np.r_[SCALE, np.deg2rad([0.0, 0.0, YAW_DEG]), BEAM_BIAS, OFFSET]
CALIBRATING = dataclasses.replace(MATCHED, dvl_states=["scale_factor", "misalignment", "beam_bias", "time_offset"],
                                  update="beams", aiding=["depth"], smoother="rts")
LS = LeastSquares(covariance="propagated", beam_noise_std=0.02)


def run(seed: int, cfg=CALIBRATING, sim=SimConfig()):
    """One simulated mission (turns, speed and depth changes) through the filter of ``cfg``. With
    a clock-offset state the epochs are first moved to an offline alignment (``calibrate`` of d
    alone, no installation), which the state refines: a linearised offset state alone is
    fragile far from its truth (Kelly et al. 2021; from 0 it ends 2.5-4.4 sigma short on 6 of
    20 seeds here)."""
    with_offset = "time_offset" in cfg.dvl_states
    traj = simulate_trajectory(12, dataclasses.replace(sim, seed=seed, mounting_deg=[0.0, 0.0, YAW_DEG],
                                                       dvl_time_offset_s=OFFSET if with_offset else 0.0))
    beams = simulate_beams(traj.dvl.v, BEAM_BIAS, SCALE, 0.02, np.random.default_rng([7, seed]))
    if with_offset:
        aligned = calibrate_offset(traj, np.zeros(len(PARAMETERS))).offsets[traj.number]
        moved = traj.with_dvl_time_offset(aligned)
        traj, beams = moved, beams[np.isin(traj.dvl.t, moved.dvl.t)]
    aids = aiding.simulate(traj.gt_at_pings, cfg, np.random.default_rng([3, seed]))
    return traj, *scored(traj, beam_updates(*LS.predict_beams(beams), janus_matrix(), DVLMount()), cfg, aids)


@pytest.fixture(scope="module")
def runs():
    return [run(seed) for seed in SEEDS]


def dvl_block(res) -> np.ndarray:
    """The DVL states' indices in the layout, in TRUTH's order."""
    L = res.layout
    return np.concatenate([np.arange(L[k].start, L[k].stop) for k in ("scale_factor", "misalignment", "beam_bias",
                                                                       "time_offset")])


def test_online_dvl_states_are_consistent_over_seeds(runs):
    """Every seed's final DVL states within 3 sigma of the truth (the clock offset the epochs' own
    plus the state's: all but one seed), and their NEES, averaged over the seeds, inside its 95%
    chi-square band; the clock offset's final std says how well the motion observes it (measured
    0.08-0.15 s with the beam noise of 0.02 m/s and a prior of 1 s)."""
    nees, offset_ok, offset_std = [], 0, []
    for traj, res, _ in runs:
        idx = dvl_block(res)
        estimate = res.dvl[-1].copy()
        estimate[-1] += traj.dvl.time_offset
        e, P = estimate - TRUTH, res.P[-1][np.ix_(idx, idx)]
        sd = np.sqrt(np.diag(P))
        assert (np.abs(e[:-1]) < 3 * sd[:-1]).all(), (e, sd)
        offset_ok += abs(e[-1]) < 3 * sd[-1]
        offset_std.append(sd[-1])
        nees.append(e @ np.linalg.solve(P, e))
    assert offset_ok >= len(runs) - 1 and max(offset_std) < 0.2, (offset_ok, offset_std)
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
    depth_error = -res.pos[:, 2] + traj.gt.at(res.t).alt
    assert np.sqrt(np.mean(depth_error**2)) < cfg.depth_std_m
    sparse = scored(traj, beam_updates(*LS.predict_beams(simulate_beams(traj.dvl.v, 0.0, 0.0, 0.02,
                                                                          np.random.default_rng(1))), janus_matrix(),
                                         DVLMount()), dataclasses.replace(cfg, fix_interval_s=10.0),
                      aiding.simulate(traj.gt_at_pings, dataclasses.replace(cfg, fix_interval_s=10.0),
                                      np.random.default_rng(2)))[1]
    assert sparse["ekf_measurements"]["position_fix"] == 12  # one per 10 s from the first epoch
