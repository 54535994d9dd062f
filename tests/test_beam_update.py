"""Beam-level DVL measurements: missing-beam scenarios, the tightly coupled update against the
velocity update it must equal with four beams, partial updates and outages, the lever arm."""

import numpy as np
import pytest

from dvlprob.config import SimConfig
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import drop_beams, janus_matrix, simulate_beams
from dvlprob.estimators import LeastSquares
from dvlprob.experiment import filter_run, navigate
from dvlprob.nav.measurements import DVLMount, beam_updates, velocity_updates
from tests.test_ekf import MATCHED

SIGMA = 0.02
T = janus_matrix()


def sim(seconds=120.0, **kw):
    traj = simulate_trajectory(12, SimConfig(duration_s=seconds, gt_samples=int(seconds), **kw))
    return traj, simulate_beams(traj.dvl.v, 0.0, 0.0, SIGMA, np.random.default_rng(3))


def test_missing_beam_scenarios():
    t = np.arange(400.0)
    beams = np.ones((400, 4))
    random = drop_beams(beams, t, 0.25, [], [], np.random.default_rng(0))
    assert 0.22 < np.isnan(random).mean() < 0.28
    np.testing.assert_array_equal(np.isnan(random), np.isnan(drop_beams(beams, t, 0.25, [], [], np.random.default_rng(0))))
    dead = drop_beams(beams, t, 0.0, [1, 2], [], np.random.default_rng(0))
    assert np.isnan(dead[:, :2]).all() and np.isfinite(dead[:, 2:]).all()
    out = drop_beams(beams, t, 0.0, [], [[150.0, 30.0]], np.random.default_rng(0))
    assert np.isnan(out[150:180]).all() and np.isfinite(out[:150]).all() and np.isfinite(out[180:]).all()
    for args, key in (((1.5, [], []), "missing_beam_prob"), ((0.0, [5], []), "dead_beams"), ((0.0, [], [[10.0]]), "outages")):
        with pytest.raises(ValueError, match=key):
            drop_beams(beams, t, *args, np.random.default_rng(0))


@pytest.mark.parametrize("dead", [[], [3]])
def test_beam_update_equals_the_ls_velocity_update(dead):
    """LS is a sufficient statistic of 3 or 4 beams with white noise: updating with the beams
    (R = sigma^2 I) and with the LS velocity (R = sigma^2 (T_p^T T_p)^-1 over the received
    beams) give the same filter."""
    traj, beams = sim()
    beams = drop_beams(beams, traj.dvl.t, 0.0, dead, [], np.random.default_rng(0))
    v, R = LeastSquares(covariance="propagated", beam_noise_std=SIGMA).predict(beams)
    res_v, m_v = filter_run(traj, v, R, MATCHED)
    res_b, m_b = navigate(traj, beam_updates(beams, np.full(beams.shape, SIGMA**2), T, DVLMount()), MATCHED)
    np.testing.assert_allclose(res_b.v_ned, res_v.v_ned, atol=1e-9)
    np.testing.assert_allclose(res_b.P, res_v.P, rtol=1e-6, atol=1e-15)
    assert m_b["ekf_measurements"]["beams_used"] == (4 - len(dead)) * m_b["ekf_measurements"]["updated"]
    # the beams' NIS is the velocity's plus the LS residual, which no state explains (4 - 3 dof)
    residual = np.nan_to_num(beams[1:] - v[1:] @ T.T)
    np.testing.assert_allclose(res_b.nis, res_v.nis + np.sum(residual**2, 1) / SIGMA**2, rtol=1e-6)


def test_partial_updates_and_an_outage():
    traj, beams = sim()
    two = drop_beams(beams, traj.dvl.t, 0.0, [1, 2], [[60.0, 30.0]], np.random.default_rng(0))
    res, m = navigate(traj, beam_updates(two, np.full(two.shape, SIGMA**2), T, DVLMount()), MATCHED)
    counts = m["ekf_measurements"]
    outage = (traj.dvl.t[1:] >= 60.0) & (traj.dvl.t[1:] < 90.0)  # the epochs after the first
    assert counts["nan"] == outage.sum() and counts["partial"] == len(res.t) - outage.sum()
    assert counts["beams_used"] == 2 * counts["partial"] and counts["updated"] == 0
    sd = np.sqrt(res.P[:, 0, 0] + res.P[:, 1, 1])
    inside = np.flatnonzero(outage)
    assert (np.diff(sd[inside]) > 0).all()  # with no beam the filter only propagates: P grows
    assert np.isfinite(res.v_ned).all()
    # the velocity update has no LS solution from two beams: zero updates
    v, R = LeastSquares(covariance="propagated").predict(two)
    counts_v = filter_run(traj, v, R, MATCHED)[1]["ekf_measurements"]
    assert counts_v["updated"] == 0 and counts_v["nan"] == len(res.t)


def test_lever_arm_compensation_on_a_turning_mission():
    """A DVL 1.5 m behind the IMU measures v + w x l: in turns, a filter that ignores it is off
    in the lateral (east/north) velocity; the compensated one is not."""
    lever = [-1.5, 0.0, -0.3]
    traj, beams = sim(seconds=400.0, lever_arm_m=lever)
    v, R = LeastSquares(covariance="propagated", beam_noise_std=SIGMA).predict(beams)
    updates = velocity_updates(v, R, DVLMount.from_config(lever, [0, 0, 0]))
    compensated = navigate(traj, updates, MATCHED)[1]["ekf_rmse"]
    ignored = filter_run(traj, v, R, MATCHED)[1]["ekf_rmse"]
    assert compensated["v_east"] < 0.7 * ignored["v_east"], (compensated, ignored)
    beam_comp = navigate(traj, beam_updates(beams, np.full(beams.shape, SIGMA**2), T,
                                            DVLMount.from_config(lever, [0, 0, 0])), MATCHED)[1]["ekf_rmse"]
    assert beam_comp["v_east"] < 0.7 * ignored["v_east"]
