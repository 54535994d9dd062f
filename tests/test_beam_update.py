"""Beam-level DVL measurements: missing-beam scenarios, the tightly coupled update against the
velocity update it must equal with four beams, partial updates and outages, the lever arm."""

import dataclasses

import numpy as np
import pytest

from dvlprob.config import DVLConfig, EKFConfig, IMUErrorConfig, SimConfig
from dvlprob.config.dvl import check as dvl_check
from dvlprob.config.ekf import check as ekf_check
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import drop_beams, janus_matrix, simulate_beams
from dvlprob.estimators import LeastSquares
from dvlprob.data.akit import load_trajectory
from dvlprob.run.scores import ins_rmse
from tests.filters import filter_run, scored
from dvlprob.nav.measurements import DVLMount, beam_updates, velocity_updates
from tests.test_ekf import MATCHED

SIGMA = 0.02
#: A tactical-grade IMU (Groves 2013, Table 4.1: gyro bias 1-10 deg/h, accel bias 1-10 mg),
#: whose pure INS drifts within minutes.
TACTICAL = IMUErrorConfig(gyro_bias_dph=1.0, accel_bias_ug=1000.0)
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
    for keys, key in (({"missing_beam_prob": 1.5}, "missing_beam_prob"), ({"dead_beams": [5]}, "dead_beams"),
                      ({"dead_beams": [2, 2]}, "dead_beams"), ({"outages": [[10.0]]}, "outages")):
        with pytest.raises(ValueError, match=key):  # the values drop_beams takes, checked with the config
            dvl_check(DVLConfig(**keys))


@pytest.mark.parametrize("dead", [[], [3]])
def test_beam_update_equals_the_ls_velocity_update(dead):
    """LS is a sufficient statistic of 3 or 4 beams with white noise: updating with the beams
    (R = sigma^2 I) and with the LS velocity (R = sigma^2 (T_p^T T_p)^-1 over the received
    beams) give the same filter."""
    traj, beams = sim()
    beams = drop_beams(beams, traj.dvl.t, 0.0, dead, [], np.random.default_rng(0))
    v, R = LeastSquares(covariance="propagated", beam_noise_std=SIGMA).predict(beams)
    res_v, m_v = filter_run(traj, v, R, MATCHED)
    res_b, m_b = scored(traj, beam_updates(beams, np.full(beams.shape, SIGMA**2), T, DVLMount()), MATCHED)
    np.testing.assert_allclose(res_b.v_ned, res_v.v_ned, atol=1e-9)
    np.testing.assert_allclose(res_b.P, res_v.P, rtol=1e-6, atol=1e-15)
    assert m_b["ekf_measurements"]["beams_used"] == (4 - len(dead)) * m_b["ekf_measurements"]["updated"]
    # the beams' NIS is the velocity's plus the LS residual, which no state explains (4 - 3 dof)
    residual = np.nan_to_num(beams[1:] - v[1:] @ T.T)
    np.testing.assert_allclose(res_b.nis, res_v.nis + np.sum(residual**2, 1) / SIGMA**2, rtol=1e-6)


def test_partial_updates_and_an_outage():
    traj, beams = sim()
    two = drop_beams(beams, traj.dvl.t, 0.0, [1, 2], [[60.0, 30.0]], np.random.default_rng(0))
    unconstrained = dataclasses.replace(MATCHED, motion_constraint=False)
    res, m = scored(traj, beam_updates(two, np.full(two.shape, SIGMA**2), T, DVLMount()), unconstrained)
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
    counts_v = filter_run(traj, v, R, unconstrained)[1]["ekf_measurements"]
    assert counts_v["updated"] == 0 and counts_v["nan"] == len(res.t)
    # with the motion constraint, the outage's pings update with it alone, the others below the beams
    counts_c = scored(traj, beam_updates(two, np.full(two.shape, SIGMA**2), T, DVLMount()), MATCHED)[1]["ekf_measurements"]
    assert counts_c["constraint"] == outage.sum() and counts_c["partial"] == counts["partial"] and counts_c["nan"] == 0
    counts_v = filter_run(traj, v, R, MATCHED)[1]["ekf_measurements"]
    assert counts_v["updated"] == 0 and counts_v["constraint"] == len(res.t)


def test_motion_constraint_observes_what_two_beams_leave_out():
    """Beams 3 and 4 alone leave the body's lateral velocity unobserved; on a mission with few
    turns it drifts like pure INS unless the motion constraint (the simulator's sway and heave
    are its error) holds it."""
    traj, beams = sim(seconds=400.0, imu_errors=TACTICAL)
    two = drop_beams(beams, traj.dvl.t, 0.0, [1, 2], [], np.random.default_rng(0))
    updates = beam_updates(two, np.full(two.shape, SIGMA**2), T, DVLMount())
    cfg = dataclasses.replace(MATCHED, p0_accel_bias_ug=TACTICAL.accel_bias_ug, p0_gyro_bias_dph=TACTICAL.gyro_bias_dph)
    off = scored(traj, updates, dataclasses.replace(cfg, motion_constraint=False))[1]
    on = scored(traj, updates, cfg)[1]
    full = scored(traj, beam_updates(beams, np.full(beams.shape, SIGMA**2), T, DVLMount()), cfg)[1]
    # measured: on / off = 0.77, 0.66, 0.63 on v_N, v_E, v_D and 0.69 in final position (the
    # mission's turns make the unobserved direction rotate, so some of it is observed anyway)
    for k in ("v_north", "v_east", "v_down"):
        assert on["ekf_rmse"][k] < 0.85 * off["ekf_rmse"][k], k
        assert full["ekf_rmse"][k] < on["ekf_rmse"][k], k  # the constraint is weaker than two more beams
    assert on["position_error_final_m"] < 0.85 * off["position_error_final_m"]


def test_two_beams_on_akit_trajectory_12_stay_far_below_pure_ins(akit_root):
    """Issue 9's dead-beam case on the straight trajectory 12: beams 1 and 2 missing throughout,
    LS's beams (honest R) through the beam update keep v_N and v_E below 0.2 x pure INS."""
    traj = load_trajectory(akit_root, 12)
    beams = simulate_beams(traj.dvl.v, 0.011, 0.0, SIGMA, np.random.default_rng(0))
    two = drop_beams(beams, traj.dvl.t, 0.0, [1, 2], [], np.random.default_rng(0))
    ls = LeastSquares(covariance="propagated", beam_noise_std=SIGMA)
    m = scored(traj, beam_updates(*ls.predict_beams(two), T, DVLMount()), EKFConfig())[1]
    ins = ins_rmse(traj)
    for k in ("v_north", "v_east"):  # measured: 0.03 x and 0.03 x
        assert m["ekf_rmse"][k] < 0.2 * ins[k], k
    assert m["ekf_measurements"]["partial"] == len(traj.dvl.t) - 2 and m["ekf_measurements"]["beams_used"] == 2 * (len(traj.dvl.t) - 2)


def test_lever_arm_compensation_on_a_turning_mission():
    """A DVL 1.5 m behind the IMU measures v + w x l: in turns, a filter that ignores it is off
    in the lateral (east/north) velocity; the compensated one is not."""
    lever = [-1.5, 0.0, -0.3]
    traj, beams = sim(seconds=400.0, lever_arm_m=lever)
    v, R = LeastSquares(covariance="propagated", beam_noise_std=SIGMA).predict(beams)
    updates = velocity_updates(v, R, DVLMount(np.asarray(lever, dtype=float)))
    compensated = scored(traj, updates, MATCHED)[1]["ekf_rmse"]
    ignored = filter_run(traj, v, R, MATCHED)[1]["ekf_rmse"]
    assert compensated["v_east"] < 0.7 * ignored["v_east"], (compensated, ignored)
    beam_comp = scored(traj, beam_updates(beams, np.full(beams.shape, SIGMA**2), T,
                                            DVLMount(np.asarray(lever, dtype=float))), MATCHED)[1]["ekf_rmse"]
    assert beam_comp["v_east"] < 0.7 * ignored["v_east"]


def test_motion_constraint_config_errors_name_the_key():
    for std, tau, key in (([0.2], [30.0, 4.0], "ekf.constraint_std_mps"), ([0.2, 0.05], [30.0, -1.0], "ekf.constraint_time_s")):
        with pytest.raises(ValueError, match=key):
            ekf_check(EKFConfig(constraint_std_mps=std, constraint_time_s=tau))
