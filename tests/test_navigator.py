"""The navigator (``dvlprob.nav.navigator``) fed one sample at a time equals the filter over the
whole trajectory's arrays (``INSDVLFilter.run``) to 1e-12: sample by sample, in random chunks,
shuffled within ``max_delay_s``, and checkpointed halfway and resumed in a new navigator. Data
later than the window is dropped and counted; a clock that jumps back resets it.

The mission is the simulator's with every part of the filter that depends on the order of things:
the clock-offset state (its IMU past each epoch), the DVL states, depth and position fixes, the
beam update with partial pings under the motion constraint."""

import logging
import pickle

import numpy as np
import pytest

from dvlprob.build import dvl_mount, filter_setup
from dvlprob.config import DVLConfig, EKFConfig, SimConfig
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix, simulate_beams
from dvlprob.estimators.ls import LeastSquares
from dvlprob.nav import aiding
from dvlprob.nav.ins import NavState, first_epoch
from dvlprob.nav.measurements import beam_updates, constrain
from dvlprob.nav.navigator import CLOCK_RESET_S, Navigator
from dvlprob.run.pings import EstimatorPings
from dvlprob.nav.results import EKFResult

#: Every order-dependent part of the filter (module docstring).
EKF = EKFConfig(update="beams", dvl_states=["scale_factor", "misalignment", "beam_bias", "time_offset"],
                aiding=["depth", "position_fix"], fix_interval_s=5.0)
TOLERANCE = 1e-12
MAX_DELAY_S = 0.3


@pytest.fixture(scope="module")
def mission():
    """A 60 s simulated mission, its DVL 0.4 s late on its clock, with LS beams (a fifth of the
    beams missing) and simulated aiding; and what the batch filter makes of it."""
    traj = simulate_trajectory(12, SimConfig(duration_s=60.0, gt_samples=60, seed=4, dvl_time_offset_s=0.4))
    rng = np.random.default_rng(4)
    beams = simulate_beams(traj.dvl.v, 0.005, 0.002, 0.02, rng)
    beams[rng.random(beams.shape) < 0.2] = np.nan
    setup = filter_setup(EKF)
    mount = dvl_mount(DVLConfig())
    constraint = setup.motion_constraint(1.0)
    measurements = constrain(beam_updates(*LeastSquares().predict_beams(beams), janus_matrix(), mount), constraint)
    aids = aiding.simulate(traj.gt_at_pings, setup.aiding, np.random.default_rng(5))
    start = NavState.from_ground_truth(traj.gt, first_epoch(traj.imu, traj.gt))
    batch = setup.filter().run(traj.imu, start, traj.dvl.epochs, measurements, aids)
    events = [(float(m.t), 1, m) for ms in aids for m in ms] + [(float(t), 2, m) for t, m in zip(traj.dvl.epochs, measurements)]
    events += [(float(t), 0, (a, g)) for t, a, g in zip(traj.imu.t, traj.imu.acc, traj.imu.gyro)]
    events.sort(key=lambda e: (e[0], e[1]))
    return traj, setup, start, batch, events


def navigator(setup, start, max_delay_s=0.0) -> Navigator:
    return Navigator(setup.filter(), start, aiding=setup.aiding, max_delay_s=max_delay_s)


def push(nav: Navigator, event) -> list:
    t, kind, sample = event
    if kind == 0:
        return nav.push_imu(t, *sample)
    return nav.push_aid(t, sample) if kind == 1 else nav.push_measurement(t, sample)


def assert_same(epochs, batch: EKFResult, layout, start):
    got = EKFResult.of(epochs, layout, start)
    assert len(got.t) == len(batch.t) > 50
    np.testing.assert_array_equal(got.ping, batch.ping)
    np.testing.assert_array_equal(got.status, batch.status)
    for key in ("t", "pos", "v_ned", "C", "b_a", "b_g", "dvl", "P", "P_prior", "Phi", "dx", "nis"):
        a, b = getattr(got, key), getattr(batch, key)
        scale = np.maximum(np.abs(b), 1e-300)
        if key == "pos":  # radians of latitude and longitude: compare in metres
            a, b, scale = a * 6.4e6, b * 6.4e6, 1.0
        assert np.nanmax(np.abs(a - b) / np.maximum(scale, np.abs(b).max() * 1e-6)) < TOLERANCE, key
    assert got.counts == batch.counts


def test_sample_by_sample_equals_the_batch_filter(mission):
    traj, setup, start, batch, events = mission
    nav = navigator(setup, start)
    epochs = [e for event in events for e in push(nav, event)] + nav.finish()
    assert_same(epochs, batch, setup.layout, start)
    assert batch.counts["position_fix"] > 5 and batch.counts["partial"] + batch.counts["constraint"] > 0
    assert nav.counts.late == nav.counts.reordered == 0 and nav.counts.epochs == len(batch.t)
    now = nav.state()  # the filter after its last epoch
    assert now["t"] == batch.t[-1] and np.array_equal(now["P"], batch.P[-1]) and np.array_equal(now["nav"].v, batch.v_ned[-1])


def test_random_chunks_equal_the_batch_filter(mission):
    traj, setup, start, batch, events = mission
    nav, rng, epochs, k = navigator(setup, start), np.random.default_rng(0), [], 0
    while k < len(events):  # IMU runs in chunks of 1-400 samples, the rest one by one
        if events[k][1] == 0:
            n = int(rng.integers(1, 400))
            run = [e for e in events[k:k + n]]
            run = run[:next((i for i, e in enumerate(run) if e[1] != 0), len(run))]
            epochs += nav.push_imu(np.array([e[0] for e in run]), np.array([e[2][0] for e in run]),
                                   np.array([e[2][1] for e in run]))
            k += len(run)
        else:
            epochs += push(nav, events[k])
            k += 1
    assert_same(epochs + nav.finish(), batch, setup.layout, start)


def test_shuffled_within_the_delay_equals_the_batch_filter(mission):
    traj, setup, start, batch, events = mission
    arrival = np.array([e[0] for e in events]) + np.random.default_rng(1).uniform(0, 0.9 * MAX_DELAY_S, len(events))
    nav = navigator(setup, start, MAX_DELAY_S)
    epochs = [e for i in np.argsort(arrival, kind="stable") for e in push(nav, events[i])] + nav.finish()
    assert nav.counts.reordered > 1000 and nav.counts.late == 0
    assert_same(epochs, batch, setup.layout, start)


def test_a_checkpoint_resumes_in_a_new_navigator(mission):
    traj, setup, start, batch, events = mission
    half = len(events) // 2
    first = navigator(setup, start, MAX_DELAY_S)
    epochs = [e for event in events[:half] for e in push(first, event)]
    saved = pickle.dumps(first.state_dict())
    for event in events[half:half + 500]:  # the first one goes on; the checkpoint is not moved by it
        push(first, event)
    resumed = navigator(setup, start, MAX_DELAY_S)
    resumed.load_state_dict(pickle.loads(saved))
    epochs += [e for event in events[half:] for e in push(resumed, event)] + resumed.finish()
    assert_same(epochs, batch, setup.layout, start)


def test_data_later_than_the_window_is_dropped_and_counted(mission):
    traj, setup, start, batch, events = mission
    nav = navigator(setup, start, MAX_DELAY_S)
    epochs = []
    for i, event in enumerate(events):
        epochs += push(nav, event)
        if i in (5000, 5001):  # an IMU sample and a DVL sample a second too late
            late = next(e for e in events[i - 200:i] if e[1] == (0 if i == 5000 else 2))
            epochs += push(nav, late)
    assert nav.counts.late == 2
    assert_same(epochs + nav.finish(), batch, setup.layout, start)


def test_a_clock_that_jumps_back_resets_the_navigator(mission, caplog):
    """Half the mission, then the rest on a clock 1000 s behind: one reset with a warning, the
    state kept across it, and the rest navigated on the new clock as well as the batch filter did."""
    traj, setup, start, batch, events = mission
    nav, half, jump = navigator(setup, start), len(events) // 2, 1000.0
    with caplog.at_level(logging.WARNING, logger="dvlprob.nav.navigator"):
        before = [e for event in events[:half] for e in push(nav, event)]
        after = [e for t, kind, s in events[half:] for e in push(nav, (t - jump, kind, s))] + nav.finish()
    assert jump > CLOCK_RESET_S and nav.counts.resets == 1 and "clock reset" in caplog.text
    assert before and after and all(e.t < events[-1][0] - jump + 1 for e in after)
    truth = traj.gt.at(np.array([e.t + jump for e in after]))
    error = np.array([e.v_ned for e in after]) - truth.v_ned
    rmse_batch = np.sqrt(np.mean((batch.v_ned - traj.gt.at(batch.t).v_ned) ** 2))
    assert np.sqrt(np.mean(error**2)) < 3 * rmse_batch, (np.sqrt(np.mean(error**2)), rmse_batch)


def test_the_per_ping_model_gives_the_batch_runs_measurements(mission):
    """The estimator in the loop (``EstimatorPings``), one ping at a time, makes the measurements
    the batch run makes for all pings at once, velocity and beam updates."""
    traj, setup, start, batch, events = mission
    beams = simulate_beams(traj.dvl.v, 0.005, 0.0, 0.02, np.random.default_rng(6))
    beams[::7, 1] = np.nan
    ls, mount = LeastSquares(covariance="propagated", beam_noise_std=0.02), dvl_mount(DVLConfig())
    v, cov = ls.predict(beams)
    for update in ("velocity", "beams"):
        pings = EstimatorPings(ls, mount, update, janus_matrix())
        for j in range(len(beams)):
            m = pings(beams[j])
            if update == "velocity":
                np.testing.assert_allclose(m.z, v[j], rtol=TOLERANCE, atol=1e-15)  # batched BLAS: 1e-16
                np.testing.assert_allclose(m.R, cov[j], rtol=TOLERANCE, atol=1e-15)
            else:
                np.testing.assert_array_equal(m.z, beams[j][np.isfinite(beams[j])])
        assert len(pings.latency_s) == len(beams)
