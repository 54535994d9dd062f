"""DVL error states, depth and position aiding, and the smoother over the INS/DVL filter, on
simulated missions whose errors are known: consistency over seeds against the chi-square band,
the aids against their noise, and config errors that name their key before any work."""

import dataclasses

import numpy as np
import pytest

from dvlprob.build import filter_setup, state_layout
from dvlprob.config import SimConfig
from dvlprob.data.sim import plan_mission, simulate_trajectory
from dvlprob.dvl import janus_matrix, mounting_dcm, simulate_beams
from dvlprob.estimators import LeastSquares
from tests.filters import scored
from dvlprob.metrics import NAV_KEYS
from dvlprob.nav.measurements import DVLMount, beam_updates
from dvlprob.nav.mission import simulate_aiding
from dvlprob.nav.smoother import smooth
from dvlprob.nav.states import DVL_VECTOR
from dvlprob.rotations import dcm_to_euler, rotvec_to_dcm

from tests.test_ekf import MATCHED, nees_band

#: One xdist worker runs this module, so that the seeds' runs (a module fixture) are made once.
pytestmark = pytest.mark.xdist_group("dvl_states")

SEEDS = range(24)
#: The test missions of every seed (the issue's "both test missions": 13 flies other manoeuvres).
MISSIONS = (12, 13)
#: The simulated DVL errors, drawn per mission from the filter's own prior (P0: s 1%, phi 1 deg
#: per axis, beta 0.02 m/s per beam), so that every state's error is a draw of what P0 claims;
#: the clock 0.7 s behind (the sample stamped t measures at t + 0.7 s) and the filter's offset
#: state starting from 0, as ``data.dvl_time_offsets=none`` leaves it.
OFFSET = 0.7
#: The filter with every DVL state; the simulator's DVL errors are constants, so no random walk.
CALIBRATING = dataclasses.replace(MATCHED, dvl_states=["scale_factor", "misalignment", "beam_bias", "time_offset"],
                                  update="beams", aiding=["depth"], smoother="rts", scale_factor_rw_rts=0.0,
                                  beam_bias_rw_mps_rts=0.0)
BEAM_NOISE = 0.02
#: A high-grade DVL's beam noise [m/s], at which model errors of a fraction of a mm/s show.
HIGH_GRADE_NOISE = 1e-3
LS = LeastSquares(covariance="propagated", beam_noise_std=BEAM_NOISE)


def draw_truth(seed: int, number: int) -> np.ndarray:
    """The mission's DVL errors [s, phi (3) [rad], beta (4) [m/s], d [s]] (``DVL_VECTOR``'s order,
    that of ``Solution.dvl``), s, phi and beta from
    ``CALIBRATING``'s prior; phi is the rotation vector of the filter's state (the DVL frame is
    turned by Exp(-[phi x]), ``mounting_of``)."""
    L = state_layout(CALIBRATING)
    sd = np.sqrt(np.diag(L.P0))[np.r_[L["scale_factor"], L["misalignment"], L["beam_bias"]]]
    return np.r_[sd * np.random.default_rng([11, seed, number]).standard_normal(8), OFFSET]


def mounting_of(phi: np.ndarray) -> list[float]:
    """The simulator's ``mounting_deg`` (roll, pitch, yaw) whose C_b^d is Exp(-[phi x]):
    ``mounting_dcm`` is the transpose of the Euler angles' DCM."""
    return list(np.rad2deg(dcm_to_euler(rotvec_to_dcm(phi))))


def run(seed: int, number: int = 12, cfg=CALIBRATING, sim=SimConfig(), draw: int | None = None,
        noise: float = BEAM_NOISE):
    """One simulated mission (turns, speed and depth changes) with the DVL errors of
    ``draw_truth`` through the filter of ``cfg``, from its priors, on beams of white noise of
    std ``noise`` that the LS covariance states: the truth, the trajectory's simulator config,
    the filter's result and scores. ``draw``: another realisation of the beams' noise on the
    same mission (``benchmarks/dvl_states_nees.py``)."""
    truth = draw_truth(seed, number)
    with_offset = "time_offset" in cfg.dvl_states
    sim = dataclasses.replace(sim, seed=seed, mounting_deg=mounting_of(truth[1:4]),
                              dvl_time_offset_s=OFFSET if with_offset else 0.0)
    traj = simulate_trajectory(number, sim)
    key = [7, seed, number] if draw is None else [7, seed, number, draw]
    beams = simulate_beams(traj.dvl.v, truth[4:8], truth[0], noise, np.random.default_rng(key))
    aids = simulate_aiding(traj, filter_setup(cfg), np.random.default_rng([3, seed, number]))
    ls = LeastSquares(covariance="propagated", beam_noise_std=noise)
    return traj, truth, sim, *scored(traj, beam_updates(*ls.predict_beams(beams), janus_matrix(), DVLMount()), cfg, aids)


@pytest.fixture(scope="module")
def runs():
    return [run(seed, number) for seed in SEEDS for number in MISSIONS]


def dvl_block(res) -> np.ndarray:
    """The DVL states' indices in the layout, in ``draw_truth``'s order."""
    L = res.layout
    return np.concatenate([np.arange(L[k].start, L[k].stop) for k in ("scale_factor", "misalignment", "beam_bias",
                                                                       "time_offset")])


def nees(res, truth: np.ndarray, name: str) -> float:
    """The final NEES of the DVL state ``name``, ``e^T P^-1 e`` with e the estimate's error and P
    its block of the final covariance: chi-square with the block's size as degrees of freedom
    when the filter is consistent (Bar-Shalom, Li & Kirubarajan 2001, sec. 5.4.2). The sum of
    the components' squared z-scores has the same mean but not that distribution where they are
    correlated, as the four beam biases are (the pattern (+, -, +, -) that no velocity makes is
    known to 1e-3 m/s, the other three to 4e-3), so a chi-square band does not hold for it."""
    e = res.dvl[-1, DVL_VECTOR[name]] - truth[DVL_VECTOR[name]]
    P = res.P[-1][res.layout[name], res.layout[name]]
    return float(e @ np.linalg.solve(P, e))


def offset_bound(traj, truth: np.ndarray, sim: SimConfig) -> float:
    """The std that the mission's motion allows the clock offset d if every other state were
    known (the Cramer-Rao bound): the beams' true rate of change, b_i^T C_b^d a^b at each ping,
    against their noise, (sum_k sum_i (b_i^T C_b^d a_k)^2 / sigma^2)^(-1/2)."""
    a = plan_mission(sim, np.random.default_rng([sim.seed, traj.number])).kinematics(traj.dvl.t + OFFSET)["a_body"]
    rates = a @ (janus_matrix() @ mounting_dcm(mounting_of(truth[1:4]))).T
    return float(np.sum(rates**2) / BEAM_NOISE**2) ** -0.5


@pytest.mark.slow
def test_online_dvl_states_are_consistent_over_seeds(runs):
    """48 missions (24 seeds, missions 12 and 13), every DVL state from its prior and the clock
    offset from 0 (truth 0.7 s). The offset ends within 3 sigma of the truth on all but at most
    one (measured: all 48, the largest 2.51 sigma), with a std 0.95-1.2x the Cramer-Rao bound of
    the mission's motion (``offset_bound``; measured 0.99-1.10x, 0.083-0.297 s: as sure as the
    motion allows, not more). Averaged over the missions, the NEES (``nees``: e^T P^-1 e of each
    block) of the scale factor, the misalignment, the beam biases and the offset lie inside their
    two-sided 95% chi-square band (measured 0.89 in [0.64, 1.44], 2.91 in [2.35, 3.73], 4.02
    in [3.24, 4.84], 1.00 in [0.64, 1.44]). Half as many missions are not enough: seeds 0-11
    alone put the misalignment's at 1.76, below their band [2.10, 4.06], and seeds 12-23 at
    4.06, at its upper end, while over 120 missions (seeds 0-59, ``benchmarks/dvl_states_nees.py
    --seeds 60 --draws 1``) it is 2.81 in [2.58, 3.45] with a spread across missions of 5.2
    against chi-square's 6: a consistent filter's 24-mission mean leaves a 95% band on one block
    of four about once in five."""
    z, ratio = [], []
    for traj, truth, sim, res, _ in runs:
        idx = dvl_block(res)
        sd = np.sqrt(np.diag(res.P[-1])[idx])
        z.append((res.dvl[-1] - truth) / sd)
        ratio.append(sd[-1] / offset_bound(traj, truth, sim))
    z, ratio = np.array(z), np.array(ratio)
    assert (np.abs(z[:, -1]) <= 3).sum() >= len(runs) - 1, z[:, -1]
    assert (0.95 < ratio).all() and (ratio < 1.2).all(), ratio
    for name in ("scale_factor", "misalignment", "beam_bias", "time_offset"):
        size = DVL_VECTOR[name].stop - DVL_VECTOR[name].start
        lo, hi = nees_band(size, len(runs))
        mean = np.mean([nees(res, truth, name) for _, truth, _, res, _ in runs])
        assert lo < mean < hi, (name, mean, (lo, hi))


@pytest.mark.slow
def test_smoothing_helps_every_velocity_and_attitude_state(runs):
    """Averaged over the seeds the smoothed RMSE is at most the forward one on every velocity and
    attitude state, yaw within 0.1% (measured: 0.46 / 0.41 / 0.54x on v_N / v_E / v_D, 1.00x
    on the attitude, which the missions start from to 1e-3 deg, ``MATCHED``), and the smoothed
    covariance is at most the filtered one at every epoch (PSD difference, to rounding)."""
    forward = np.mean([[m["ekf_rmse"][k] for k in NAV_KEYS] for *_, m in runs], axis=0)
    smoothed = np.mean([[m["smoothed"]["ekf_rmse"][k] for k in NAV_KEYS] for *_, m in runs], axis=0)
    assert (smoothed[:-1] <= forward[:-1]).all() and smoothed[-1] <= 1.001 * forward[-1], (smoothed, forward)
    res = runs[0][3]
    P_s = smooth(res).P
    # to rounding: an eigenvalue of a symmetric matrix is exact to about eps ||P||_2 (Golub & Van Loan 2013, sec. 8.1)
    rounding = 10 * np.finfo(float).eps
    assert all(np.linalg.eigvalsh(P - Q).min() > -rounding * np.linalg.norm(P, 2) for P, Q in zip(res.P, P_s))


def test_position_fixes_every_second_hold_the_position_at_their_noise():
    """Fixes of 0.1 m every second: the horizontal position error stays at or below the fix noise
    (RMSE over the run), and a depth sensor of 0.05 m holds the depth error below it."""
    cfg = dataclasses.replace(MATCHED, aiding=["depth", "position_fix"], fix_interval_s=1.0, fix_std_m=0.1)
    traj, _, _, res, m = run(0, cfg=cfg, sim=SimConfig(duration_s=120.0, gt_samples=120))
    assert m["ekf_measurements"]["position_fix"] == m["ekf_measurements"]["depth"] == len(res.t)
    assert m["position_rmse_m"] < cfg.fix_std_m, m["position_rmse_m"]
    depth_error = -res.pos[:, 2] + traj.gt.at(res.t).alt
    assert np.sqrt(np.mean(depth_error**2)) < cfg.depth_std_m
    sparse = scored(traj, beam_updates(*LS.predict_beams(simulate_beams(traj.dvl.v, 0.0, 0.0, 0.02,
                                                                          np.random.default_rng(1))), janus_matrix(),
                                         DVLMount()), dataclasses.replace(cfg, fix_interval_s=10.0),
                      simulate_aiding(traj, filter_setup(cfg, fix_interval_s=10.0),
                                      np.random.default_rng(2)))[1]
    assert sparse["ekf_measurements"]["position_fix"] == 12  # one per 10 s from the first epoch


def test_the_misalignment_state_is_a_rotation_vector_at_a_high_grade_dvls_noise():
    """A DVL of 1 mm/s beam noise turned by a mounting error of about 1 deg per axis (``draw_truth``),
    with depth aiding, an error-free IMU and no other DVL error, over 200 s: the filter's
    misalignment (rotation vector, ``mounting_of``) ends within 3 sigma of the truth on every axis
    of seeds 0 and 1, missions 12 and 13 (measured: |z| <= 2.0). The first-order model
    (I - [phi x]) left |phi|^2 |u| / 2 (1 mm/s at 2 m/s) in every velocity, which the filter took
    for pitch misalignment: 8.5 sigma off on seed 1's mission 13 (14.9 over 400 s)."""
    cfg = dataclasses.replace(CALIBRATING, dvl_states=["misalignment"], update="beams", aiding=["depth"],
                              smoother="none")
    z = []
    for seed, number in ((0, 12), (0, 13), (1, 12), (1, 13)):
        phi = draw_truth(seed, number)[DVL_VECTOR["misalignment"]]
        sim = SimConfig(seed=seed, mounting_deg=mounting_of(phi), duration_s=200.0, gt_samples=200,
                        imu_errors=dataclasses.replace(SimConfig().imu_errors, enabled=False))
        traj = simulate_trajectory(number, sim)
        beams = simulate_beams(traj.dvl.v, 0.0, 0.0, HIGH_GRADE_NOISE, np.random.default_rng([7, seed, number]))
        aids = simulate_aiding(traj, filter_setup(cfg), np.random.default_rng([3, seed, number]))
        ls = LeastSquares(covariance="propagated", beam_noise_std=HIGH_GRADE_NOISE)
        res, _ = scored(traj, beam_updates(*ls.predict_beams(beams), janus_matrix(), DVLMount()), cfg, aids)
        mis = res.layout["misalignment"]
        z.append((res.dvl[-1, DVL_VECTOR["misalignment"]] - phi) / np.sqrt(np.diag(res.P[-1])[mis]))
    assert (np.abs(np.array(z)) <= 3).all(), np.round(z, 2)


def test_the_clock_offsets_jacobian_takes_the_acceleration_at_the_epoch():
    """The offset's H is the body acceleration at the epoch, the INS's body velocity differenced
    over 0.2 s centred on it (``ACCELERATION_SPAN_S``). At 1 mm/s beam noise, with every DVL state
    and the IMU's errors, seed 3's mission 13 ends within 3 sigma of the 0.7 s offset (measured
    0.3 sigma); with the difference over the 0.2 s before the epoch, which lags the acceleration by
    0.1 s, it ended 11.8 sigma off."""
    _, truth, _, res, _ = run(3, 13, noise=HIGH_GRADE_NOISE)
    tau = res.layout["time_offset"]
    z = (res.dvl[-1, DVL_VECTOR["time_offset"]] - truth[DVL_VECTOR["time_offset"]]) / np.sqrt(np.diag(res.P[-1])[tau])
    assert abs(z[0]) <= 3, z


def test_a_slow_acceleration_near_the_accelerometers_noise_counts_on_every_epoch():
    """The offset's H takes the INS's acceleration as it is. On seed 5's mission 12 at 1 mm/s beam
    noise, the offset state alone, no DVL error and the simulator's accelerometer noise alone (no
    IMU bias), the offset ends within 3 sigma of 0.7 s (measured -1.7 sigma). When each
    component within 3 sigma of the span's noise (2e-3 m/s^2) was set to 0, the slow accelerations
    near that level counted on some epochs and not on others, and it ended 10.3 sigma off."""
    imu = dataclasses.replace(SimConfig().imu_errors, gyro_bias_dph=0.0, accel_bias_ug=0.0)
    traj = simulate_trajectory(12, SimConfig(seed=5, dvl_time_offset_s=OFFSET, imu_errors=imu))
    beams = simulate_beams(traj.dvl.v, 0.0, 0.0, HIGH_GRADE_NOISE, np.random.default_rng([7, 5, 12]))
    cfg = dataclasses.replace(CALIBRATING, dvl_states=["time_offset"], smoother="none")
    aids = simulate_aiding(traj, filter_setup(cfg), np.random.default_rng([3, 5, 12]))
    ls = LeastSquares(covariance="propagated", beam_noise_std=HIGH_GRADE_NOISE)
    res, _ = scored(traj, beam_updates(*ls.predict_beams(beams), janus_matrix(), DVLMount()), cfg, aids)
    tau = res.layout["time_offset"]
    z = (res.dvl[-1, DVL_VECTOR["time_offset"]] - OFFSET) / np.sqrt(res.P[-1][tau, tau][0, 0])
    assert abs(z) <= 3, z


def test_a_clock_offset_state_takes_no_epoch_past_gt():
    """A-KIT's IMU runs 0.9 s past GT's last epoch, so an estimated offset can put a DVL sample
    where GT judges nothing: the filter does not take it there, as a sample that a known offset
    puts there is dropped (``Trajectory.with_dvl_time_offset``), and the run is scored up to GT's
    end. Here GT ends 10 s before the IMU and the offset state starts from 0 against a true 0.7 s;
    before, scoring stopped the run ("GT spans 0.000-89.899 s; asked for 1.010-99.012 s")."""
    sim = SimConfig(seed=0, dvl_time_offset_s=OFFSET, duration_s=100.0, gt_samples=100)
    traj = simulate_trajectory(12, sim)
    short = dataclasses.replace(traj, gt=traj.gt.at(traj.gt.t[traj.gt.t <= 90.0]))
    beams = simulate_beams(traj.dvl.v, 0.0, 0.0, BEAM_NOISE, np.random.default_rng(0))
    cfg = dataclasses.replace(CALIBRATING, dvl_states=["time_offset"], aiding=[], smoother="none")
    res, scores = scored(short, beam_updates(*LS.predict_beams(beams), janus_matrix(), DVLMount()), cfg)
    assert 88.0 < res.t[-1] <= 90.0 and np.isfinite(scores["ekf_rmse"]["v_north"]), res.t[-1]
