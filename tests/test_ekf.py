import copy
import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from dvlprob.build import state_layout, dvl_mount, filter_setup
from dvlprob.config import AIDS, DVL_STATES, DVLConfig, EKFConfig, SimConfig
from dvlprob.data.akit import load_trajectory
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix, simulate_beams
from dvlprob.estimators import LeastSquares
from dvlprob.run.scores import ins_rmse
from tests.filters import filter_run, scored
from dvlprob.metrics import NAV_KEYS, attitude_error
from dvlprob.nav.ekf import INSDVLFilter
from dvlprob.nav.aiding import DepthMeasurement, PositionFix
from dvlprob.nav.measurements import (BeamUpdate, DVLMount, MotionConstraint, VelocityUpdate, beam_updates,
                                     velocity_updates)
from dvlprob.nav.states import DVLCalibration, FilterState, IMUSample
from dvlprob.nav.ins import NavState, mechanize
from dvlprob.rotations import euler_to_dcm, rotvec_to_dcm

SIM = SimConfig()
#: The EKF's noise model matched to the simulator's IMU (constant biases, white noise), GT start.
MATCHED = EKFConfig(accel_vrw_ug_rthz=SIM.imu_errors.accel_vrw_ug_rthz, gyro_arw_dpsh=SIM.imu_errors.gyro_arw_dpsh,
                    accel_bias_rw_ug_rts=1e-3, gyro_bias_rw_dph_rts=1e-6, p0_velocity=1e-3,
                    p0_attitude_deg=[1e-3] * 3, p0_accel_bias_ug=SIM.imu_errors.accel_bias_ug,
                    p0_gyro_bias_dph=SIM.imu_errors.gyro_bias_dph)
LS_EXACT = LeastSquares(covariance="propagated", beam_noise_std=0.02)
SEEDS = range(5)


def sim_run(seed, r_scale=1.0, cfg=MATCHED):
    traj = simulate_trajectory(12, SimConfig(seed=seed))
    beams = simulate_beams(traj.dvl.v, 0.0, 0.0, 0.02, np.random.default_rng([7, seed]))
    v, R = LS_EXACT.predict(beams)
    res, m = filter_run(traj, v, r_scale * R, cfg)
    return res, {**m, "ins_rmse": ins_rmse(traj)}


def nees_band(n_states, runs, p=0.95):
    return chi2.ppf([(1 - p) / 2, (1 + p) / 2], n_states * runs) / runs


def test_monte_carlo_nees_in_band_and_errors_bounded():
    runs = [sim_run(seed)[1] for seed in SEEDS]
    lo, hi = nees_band(3, len(runs))
    for key in ("nees_velocity", "nees_attitude"):
        mean = np.mean([m[key] for m in runs])
        assert lo < mean < hi, (key, mean, (lo, hi))
    # the innovations of a consistent filter are white with covariance S: NIS ~ chi2(3) per update
    updates = sum(m["ekf_measurements"]["updated"] for m in runs)
    nis_lo, nis_hi = nees_band(3, updates)
    nis = np.mean([m["nis_mean"] for m in runs])
    assert nis_lo < nis < nis_hi, (nis, (nis_lo, nis_hi))
    for m in runs:
        assert max(m["ekf_rmse"][k] for k in NAV_KEYS[:3]) < 0.02  # m/s, DVL-aided
        assert max(m["ekf_rmse"][k] for k in NAV_KEYS[3:]) < 0.01  # deg
        for key in NAV_KEYS[:3]:
            assert m["ekf_rmse"][key] < m["ins_rmse"][key], key
        assert m["ekf_measurements"]["updated"] == 399


def test_nees_detects_an_overconfident_filter():
    """The band above can fail: a filter told R is 20x smaller than it is leaves it."""
    runs = [sim_run(seed, r_scale=0.05)[1] for seed in SEEDS[:3]]
    assert np.mean([m["nees_velocity"] for m in runs]) > nees_band(3, len(runs))[1]
    updates = sum(m["ekf_measurements"]["updated"] for m in runs)
    assert np.mean([m["nis_mean"] for m in runs]) > nees_band(3, updates)[1]


#: Every optional state and aid: the 23-state layout.
FULL = dataclasses.replace(EKFConfig(), dvl_states=list(DVL_STATES), aiding=list(AIDS), update="beams")


def with_error(x: FilterState, dx: np.ndarray) -> FilterState:
    """The estimate that is off from x by dx (estimate minus truth): the feedback run backwards."""
    estimate = copy.deepcopy(x)
    estimate.correct(-dx)
    return estimate


@pytest.mark.parametrize("lever_arm,mounting_deg", [([0, 0, 0], [0, 0, 0]), ([-1.5, 0.2, -0.3], [0.5, -1.0, 45.0])])
def test_measurement_matrix_is_the_jacobian(lever_arm, mounting_deg):
    """H of every measurement model against central differences of its h over all 24 error
    states, at a DVL calibration away from zero: the velocity and the beams (eq. (2) of
    dvlprob.nav.measurements), the motion constraint, depth and a position fix. The clock offset
    enters h through the epoch (``INSDVLFilter.run``), so its column is the DVL's rate of change,
    (1 + s) Exp(-[phi x]) C_b^d a^b, by rows of T for the beams, and zero for the other models."""
    C, v = euler_to_dcm(np.array([0.1, -0.05, 2.0])), np.array([1.2, -1.5, 0.1])
    w, a = np.array([0.01, -0.02, 0.05]), np.array([0.03, -0.02, 0.01])  # true body rate and dv^b/dt
    layout = state_layout(FULL)
    x = FilterState(NavState(0.0, np.array([0.57, 0.61, -20.0]), v, C), layout, np.zeros(6),
                    DVLCalibration(0.01, np.deg2rad([0.3, -0.2, 1.0]), np.array([0.01, -0.01, 0.005, 0.0]), 0.3))
    mount = dvl_mount(DVLConfig(lever_arm_m=lever_arm, mounting_deg=mounting_deg))
    T = janus_matrix()
    models = {"velocity": VelocityUpdate(np.zeros(3), np.eye(3), mount),
              "beams": BeamUpdate.received(np.array([1.0, np.nan, 1.0, 1.0]), np.ones(4), T, mount),
              "constraint": MotionConstraint.from_statistics([0.2, 0.05], [30.0, 4.0], 1.0),
              "depth": DepthMeasurement(np.array([20.0]), np.eye(1), -0.5),  # taken 0.5 s before the epoch
              "position_fix": PositionFix(0.57, 0.61, np.eye(2), -0.5)}
    b_g = layout["b_g"]
    for name, m in models.items():
        def z_hat(dx):  # w_hat = w~ - b_hat = w - db_g
            return m.h(with_error(x, dx), IMUSample(w - dx[b_g], a))

        step = np.full(layout.n, 1e-7)
        step[layout["p"]] = 1e-3  # metres: 1e-7 m of latitude is below float64's resolution of it
        J = np.column_stack([(z_hat(e) - z_hat(-e)) / (2 * h) for e, h in zip(np.diag(step), step)])
        H = m.H(x, IMUSample(w, a))
        rate = {"velocity": np.eye(3), "beams": T[[0, 2, 3]]}.get(name, np.zeros((len(J), 3))) @ (
            (1.01 * rotvec_to_dcm(-x.dvl.misalignment)) @ mount.C_bd @ a)
        np.testing.assert_allclose(H[:, layout["time_offset"]][:, 0], rate, atol=1e-12, err_msg=name)
        J[:, layout["time_offset"]] = rate[:, None]
        np.testing.assert_allclose(H, J, atol=2e-6, err_msg=name)
    if not any(lever_arm):  # at the IMU, unrotated, no calibration: the body velocity C^T v
        plain = FilterState(NavState(0.0, np.zeros(3), v, C), layout)
        np.testing.assert_allclose(mount.velocity(plain, IMUSample(w, a)), C.T @ v)
        constraint = models["constraint"]
        np.testing.assert_allclose(constraint.h(plain, IMUSample(w, a)), (C.T @ v)[1:])  # the body velocity's y and z
        np.testing.assert_allclose(np.diag(constraint.R), [2 * 0.2**2 * 30.0, 2 * 0.05**2 * 4.0])


def test_an_aid_is_predicted_at_the_time_it_was_taken():
    """A depth and a position fix taken 0.7 s before the epoch they update at (a DVL clock offset
    of 0.7 s moves the epoch, not the other sensors' times): h at GT's state at the epoch is GT's
    depth and horizontal position at the aid's own time, to within the acceleration's a L^2 / 2
    (measured over the 400 s mission: 0.046 m in depth as a depth change starts or stops, 0.091 m
    horizontally in the turns), where the epoch's own position is up to 0.27 m (depth) and 1.7 m
    (fix) away."""
    gt = simulate_trajectory(12, SimConfig()).gt
    lag, layout = 0.7, state_layout(dataclasses.replace(EKFConfig(), aiding=["depth"]))
    worst, moved = np.zeros(2), np.zeros(2)
    for i in range(1, len(gt.t)):
        x = FilterState(NavState.from_ground_truth(gt, i), layout)
        then = gt.at(np.array([gt.t[i] - lag]))
        depth = DepthMeasurement(-then.alt, np.eye(1), float(gt.t[i] - lag))
        fix = PositionFix(float(then.lat[0]), float(then.lon[0]), np.eye(2), float(gt.t[i] - lag))
        worst = np.maximum(worst, [abs(depth.h(x, None)[0] - depth.z[0]), np.abs(fix.h(x, None)).max()])
        moved = np.maximum(moved, [abs(gt.alt[i] - then.alt[0]), np.abs(fix.h(x, None) + x.nav.v[:2] * lag).max()])
    assert (worst < [0.06, 0.12]).all() and (moved > [0.25, 1.5]).all(), (worst, moved)


def test_transition_matches_the_nonlinear_ins():
    """Phi over 1 s predicts how a small error in v, attitude and the biases grows in the INS."""
    traj = simulate_trajectory(3, SimConfig())
    k = slice(3000, 3100)  # one second in the middle of the mission
    imu_t, acc, gyro = traj.imu.t[k], traj.imu.acc[k], traj.imu.gyro[k]
    start = NavState(float(traj.imu.t[2999]), np.array([traj.gt.lat[30], traj.gt.lon[30], traj.gt.alt[30]]),
                     np.array([1.5, -1.0, 0.1]), euler_to_dcm(np.array([0.05, 0.02, 1.0])))
    dx = np.concatenate([[0.01, -0.02, 0.005], np.deg2rad([0.05, -0.03, 0.1]), [2e-3, -1e-3, 5e-4], [1e-5, 2e-5, -1e-5]])
    est = NavState(start.t, start.pos, start.v + dx[:3], rotvec_to_dcm(dx[3:6]) @ start.C)
    truth_w = mechanize(start, imu_t, acc, gyro)
    est_w = mechanize(est, imu_t, acc - dx[6:9], gyro - dx[9:12])  # f_hat = f~ - b_hat, db = b_hat - b
    f = filter_setup(EKFConfig(covariance_interval_s=0.01)).filter()
    Phi = np.linalg.multi_dot(f.discretize(start, truth_w)[0][::-1])
    predicted = Phi @ dx
    actual_dv = est_w.v[-1] - truth_w.v[-1]
    actual_psi = attitude_error(est_w.attitude(-1), truth_w.attitude(-1))
    np.testing.assert_allclose(actual_dv, predicted[:3], rtol=0.02, atol=1e-5)
    np.testing.assert_allclose(actual_psi, predicted[3:6], rtol=0.02, atol=1e-8)


def test_akit_trajectory_12_ekf_beats_dead_reckoning(akit_root):
    traj = load_trajectory(akit_root, 12)
    beams = simulate_beams(traj.dvl.v, 0.011, 0.0, 0.02, np.random.default_rng(0))
    v, R = LeastSquares().predict(beams)
    _, m = filter_run(traj, v, R, EKFConfig())
    ekf, ins = m["ekf_rmse"], ins_rmse(traj)
    for key in ("v_north", "v_east", "v_down", "roll_deg", "yaw_deg"):
        assert ekf[key] < ins[key], key
    # Pitch: the FOG INS started from GT already sits at the data's floor on this trajectory
    # (0.054 deg RMSE, zero mean, the same with error-free DVL aiding), so the EKF can only tie.
    assert ekf["pitch_deg"] < 1.02 * ins["pitch_deg"]
    assert np.linalg.norm([ekf[k] for k in NAV_KEYS[3:]]) < np.linalg.norm([ins[k] for k in NAV_KEYS[3:]])
    assert max(ekf[k] for k in NAV_KEYS[:3]) < 0.03 and min(ins[k] for k in NAV_KEYS[:2]) > 0.3


@pytest.mark.parametrize("constraint", [False, True])
def test_nan_velocities_and_bad_covariances_are_counted_skips(constraint):
    """NaN velocities are skipped, or, with the motion constraint, updated with it alone."""
    traj = simulate_trajectory(12, SimConfig(duration_s=60.0, gt_samples=60))
    v, R = LS_EXACT.predict(simulate_beams(traj.dvl.v, 0.0, 0.0, 0.02, np.random.default_rng(1)))
    v[5:9] = np.nan  # too few beams
    R[20] = np.diag([1e-4, -1e-4, 1e-4])  # indefinite
    R[21, 0, 1] = 1e-3  # asymmetric
    R[22] = np.nan
    res, m = filter_run(traj, v, R, dataclasses.replace(MATCHED, motion_constraint=constraint))
    nan = "constraint" if constraint else "nan"
    assert m["ekf_measurements"] == {"updated": 52, "partial": 0, "constraint": 0, "nan": 0, "bad_R": 3, "gated": 0,
                                     nan: 4, "beams_used": 52 * 4}
    assert set(res.status[[4, 5, 6, 7]]) == {nan} and set(res.status[[19, 20, 21]]) == {"bad_R"}
    assert np.isfinite(res.v_ned).all() and np.isfinite(res.P).all()


def test_a_zero_R_is_floored_with_a_warning_and_navigates_as_a_small_one(caplog):
    """Noise-free DVL velocities with R = 0 (issue 48: every update refused, the pure INS): R is
    floored at the DVL's resolution, said once and counted, and the filter is within 1.1x of the
    same run with a small R above the floor (2 mm/s)."""
    traj = simulate_trajectory(12, SimConfig(duration_s=120.0, gt_samples=120))
    v = traj.dvl.v.copy()
    zero, small = np.zeros((len(v), 3, 3)), np.broadcast_to(0.002**2 * np.eye(3), (len(v), 3, 3))
    with caplog.at_level("WARNING", logger="dvlprob.nav.ekf"):
        _, m0 = filter_run(traj, v, zero, MATCHED)
    _, m1 = filter_run(traj, v, small, MATCHED)
    assert sum("floored" in r.getMessage() for r in caplog.records) == 1
    assert m0["ekf_measurements"]["floored_R"] == m0["ekf_measurements"]["updated"] + m0["ekf_measurements"]["gated"]
    assert "floored_R" not in m1["ekf_measurements"] and m0["ekf_measurements"]["updated"] > 0.9 * len(v)
    assert m0["position_rmse_m"] <= 1.1 * m1["position_rmse_m"] and m0["position_rmse_m"] < 0.5
    for k in ("v_north", "v_east", "v_down"):
        assert m0["ekf_rmse"][k] <= 1.1 * m1["ekf_rmse"][k]


def test_innovation_gate_rejects_an_outlier():
    traj = simulate_trajectory(12, SimConfig(duration_s=60.0, gt_samples=60))
    v, R = LS_EXACT.predict(simulate_beams(traj.dvl.v, 0.0, 0.0, 0.02, np.random.default_rng(1)))
    v[30] += [3.0, 0.0, 0.0]
    _, m = filter_run(traj, v, R, MATCHED)  # the default gate
    assert m["ekf_measurements"]["gated"] == 1
    _, m_off = filter_run(traj, v, R, dataclasses.replace(MATCHED, gate_probability=None))
    assert m_off["ekf_measurements"]["gated"] == 0 and m_off["ekf_rmse"]["v_north"] > m["ekf_rmse"]["v_north"]


@pytest.mark.parametrize("damage", ["gap", "nan"])
def test_bad_imu_is_a_clear_error(damage):
    traj = simulate_trajectory(12, SimConfig(duration_s=30.0, gt_samples=30))
    t, acc = traj.imu.t.copy(), traj.imu.acc.copy()
    if damage == "gap":
        t[1500:] += 0.5
        match = r"IMU gap of 0.51 s after t = 15.0 s"
    else:
        acc[700, 1] = np.nan
        match = r"IMU sample at t = 7.01 s is not finite"
    imu = type(traj.imu)(t=t, acc=acc, gyro=traj.imu.gyro)
    f = filter_setup(MATCHED).filter()
    with pytest.raises(ValueError, match=match):
        f.run(imu, NavState.from_ground_truth(traj.gt, 0), traj.dvl.t,
              velocity_updates(traj.dvl.v, np.tile(1e-4 * np.eye(3), (30, 1, 1)), DVLMount()))


#: The 12-state filter on A-KIT 12 before the state layout became data (git 43867fc): LS beams
#: with bias 0.011, scale 0.01, noise 0.02 (seed 0), lever arm (-1.6, 0, -0.7) m, mounting yaw
#: 0.5 deg; per update type the EKF RMSE (NAV_KEYS), final position [m], mean NIS, and P's
#: diagonal at the last epoch.
TODAY = {
    "velocity": ([0.04119710459764665, 0.03701046530438727, 0.013113310523216475, 0.08967804144401306,
                  0.053526453879934606, 0.018999340098467793, 16.452278709713305, 3.7332935556863633],
                 [7.006771831992621e-05, 6.933706108713327e-05, 5.684256533779707e-06, 9.906270445334912e-09,
                  1.0133364687136616e-08, 1.342402931339793e-07, 8.97662300241474e-07, 9.217537070317201e-07,
                  5.285784363048193e-09, 2.558754468255325e-14, 2.5383962835321242e-14, 6.812963341465232e-14]),
    "beams": ([0.04119710459764671, 0.03701046530438735, 0.01311331052321648, 0.08967804144401309,
               0.0535264538799342, 0.018999340098467793, 16.452278709713305, 3.5385132856955277],
              [7.006771831992614e-05, 6.933706108713309e-05, 5.6842565337797045e-06, 9.906270445334914e-09,
               1.0133364687136616e-08, 1.342402931339793e-07, 8.976623002414738e-07, 9.217537070317201e-07,
               5.285784363048191e-09, 2.5587544682553308e-14, 2.538396283532115e-14, 6.812963341465232e-14]),
}


def test_without_extra_states_the_filter_is_todays(akit_root):
    traj = load_trajectory(akit_root, 12)
    beams = simulate_beams(traj.dvl.v, 0.011, 0.01, 0.02, np.random.default_rng(0))
    ls = LeastSquares(covariance="propagated", beam_noise_std=0.02)
    mount = dvl_mount(DVLConfig(lever_arm_m=[-1.6, 0.0, -0.7], mounting_deg=[0.0, 0.0, 0.5]))
    updates = {"velocity": velocity_updates(*ls.predict(beams), mount, beams),
               "beams": beam_updates(*ls.predict_beams(beams), janus_matrix(), mount)}
    for name, measurements in updates.items():
        res, m = scored(traj, measurements, EKFConfig())
        assert res.layout.n == 12
        scores, P_diag = TODAY[name]
        np.testing.assert_allclose([m["ekf_rmse"][k] for k in NAV_KEYS] + [m["position_error_final_m"], m["nis_mean"]],
                                   scores, rtol=1e-12, err_msg=name)
        np.testing.assert_allclose(np.diag(res.P[-1]), P_diag, rtol=1e-12, err_msg=name)


def test_a_filter_run_is_made_once_per_process_for_the_same_inputs(monkeypatch):
    """``navigate`` runs the filter once for equal inputs (new objects of the same values) and
    returns a copy each time, so a caller's change does not reach the next; any changed input (one
    R, the smoother) is a new run; beyond its bytes the least recently used is dropped."""
    from dvlprob import memo
    from dvlprob.nav import mission

    monkeypatch.setattr(mission, "solutions", memo.Remembered(mission.REMEMBERED_BYTES))
    runs = []
    start = INSDVLFilter.start  # once per run
    monkeypatch.setattr(INSDVLFilter, "start", lambda self, *a, **k: runs.append(1) or start(self, *a, **k))
    setup = filter_setup(MATCHED)
    traj = simulate_trajectory(12, SimConfig(duration_s=60.0, gt_samples=60, seed=3))
    v, R = LS_EXACT.predict(simulate_beams(traj.dvl.v, 0.0, 0.0, 0.02, np.random.default_rng(3)))
    first, _ = mission.navigate(traj, velocity_updates(v, R, DVLMount()), setup)
    expected = first.v_ned.copy()
    first.v_ned[:] = 0.0
    again, _ = mission.navigate(copy.deepcopy(traj), velocity_updates(v.copy(), R.copy(), DVLMount()), setup)
    assert len(runs) == 1
    np.testing.assert_array_equal(again.v_ned, expected)
    np.testing.assert_array_equal(again.P, mission.run_filter(traj, velocity_updates(v, R, DVLMount()), setup)[0].P)
    runs.clear()
    other = R.copy()
    other[5] *= 2.0
    mission.navigate(traj, velocity_updates(v, other, DVLMount()), setup)
    _, smoothed = mission.navigate(traj, velocity_updates(v, R, DVLMount()), filter_setup(MATCHED, smoother="rts"))
    assert len(runs) == 2 and smoothed is not None
    assert len(mission.solutions.results) == 3
    state = NavState(0.0, np.zeros(3), np.zeros(3), np.eye(3))
    assert memo.array_bytes((np.zeros(5), [state, state])) == 8 * (5 + 2 * (3 + 3 + 9))  # arrays in lists and fields
    monkeypatch.setattr(mission.solutions, "max_bytes", 0)  # a new run leaves only itself
    mission.navigate(traj, velocity_updates(v, 3.0 * R, DVLMount()), setup)
    assert len(runs) == 3 and len(mission.solutions.results) == 1
    mission.navigate(traj, velocity_updates(v, R, DVLMount()), setup)
    mission.navigate(traj, velocity_updates(v, R, DVLMount()), setup)
    assert len(runs) == 4 and len(mission.solutions.results) == 1


def test_pure_ins_is_made_once_per_process_for_the_same_imu_and_gt(monkeypatch):
    """``dead_reckon``, which every job's data checks and scores call, runs once for an equal IMU
    and GT and hands out copies; another IMU is another run."""
    from dvlprob import memo
    from dvlprob.nav import ins

    monkeypatch.setattr(ins, "dead_reckonings", memo.Remembered(ins.REMEMBERED_BYTES))
    runs = []
    run = ins.run_dead_reckoning
    monkeypatch.setattr(ins, "run_dead_reckoning", lambda imu, gt: runs.append(1) or run(imu, gt))
    traj = simulate_trajectory(12, SimConfig(duration_s=30.0, gt_samples=30, seed=4))
    idx, states = ins.dead_reckon(traj.imu, traj.gt)
    states[-1].v[:] = 0.0
    again = ins.dead_reckon(copy.deepcopy(traj.imu), copy.deepcopy(traj.gt))
    assert len(runs) == 1 and np.abs(again[1][-1].v).max() > 0.5
    np.testing.assert_array_equal(again[0], idx)
    np.testing.assert_array_equal([s.v for s in again[1]], [s.v for s in run(traj.imu, traj.gt)[1]])
    other = dataclasses.replace(traj.imu, acc=traj.imu.acc + 1e-3)
    ins.dead_reckon(other, traj.gt)
    assert len(runs) == 2
