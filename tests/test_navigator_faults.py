"""The navigator survives its sensors (issue 49): a 120 s simulated mission (LS beams, depth and
fixes every 5 s) pushed sample by sample with one fault each, against the same mission clean.
Every fault is dropped or bridged, counted by kind, and the navigation ends within 1 m of the
clean run's; the IMU gap within what the DVL and the aids over the gap allow, with P covering
the error."""

import copy
import itertools

import numpy as np
import pytest

from dvlprob.build import dvl_mount, filter_setup
from dvlprob.config import DVLConfig, EKFConfig, SimConfig
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix, simulate_beams
from dvlprob.earth import ned_displacement
from dvlprob.estimators.ls import LeastSquares
from dvlprob.nav import aiding
from dvlprob.nav.ins import NavState, first_epoch
from dvlprob.nav.measurements import beam_updates, constrain
from dvlprob.nav.navigator import Navigator

EKF = EKFConfig(update="beams", aiding=["depth", "position_fix"], fix_interval_s=5.0)
IMU, AID, DVL = 0, 1, 2


@pytest.fixture(scope="module")
def mission():
    """The mission's samples as events (stamp, kind, sample) in stamp order, and its setup."""
    traj = simulate_trajectory(12, SimConfig(duration_s=120.0, gt_samples=120, seed=3))
    beams = simulate_beams(traj.dvl.v, 0.0, 0.0, 0.02, np.random.default_rng(3))
    setup = filter_setup(EKF)
    measurements = constrain(beam_updates(*LeastSquares().predict_beams(beams), janus_matrix(), dvl_mount(DVLConfig())),
                             setup.motion_constraint(1.0))
    aids = aiding.simulate(traj.gt_at_pings, setup.aiding, np.random.default_rng(5))
    start = NavState.from_ground_truth(traj.gt, first_epoch(traj.imu, traj.gt))
    events = [(float(m.t), AID, m) for ms in aids for m in ms] + [(float(t), DVL, m) for t, m in zip(traj.dvl.epochs, measurements)]
    events += [(float(t), IMU, (a, g)) for t, a, g in zip(traj.imu.t, traj.imu.acc, traj.imu.gyro)]
    events.sort(key=lambda e: (e[0], e[1]))
    return traj, setup, start, events


def navigate(setup, start, events, blocks=False):
    """The navigator over the events, one at a time, or with ``blocks`` each run of IMU samples
    between two other events pushed as one block (the batch run's way, and the door's vectorized
    path); its epochs and counts."""
    nav = Navigator(setup.filter(), start, aiding=setup.aiding)
    epochs = []
    for kind, run in itertools.groupby(events, key=lambda e: e[1]):
        run = list(run)
        if kind == IMU and blocks:
            epochs += nav.push_imu(np.array([e[0] for e in run]), np.array([e[2][0] for e in run]),
                                   np.array([e[2][1] for e in run]))
            continue
        for t, _, sample in run:
            if kind == IMU:
                epochs += nav.push_imu(t, *sample)
            else:
                epochs += nav.push_aid(t, sample) if kind == AID else nav.push_measurement(t, sample)
    epochs += nav.finish()
    return epochs, nav.counts


def offset_m(a, b) -> float:
    """Horizontal distance [m] between two positions (lat, lon, h)."""
    return float(np.linalg.norm(ned_displacement(*a, *b)[:2]))


@pytest.fixture(scope="module")
def clean(mission):
    _, setup, start, events = mission
    return navigate(setup, start, events)


def shifted(e, dt):
    """An event dt [s] later on the vehicle's clock: an aid's model is stamped by it too (as
    ``push_depth`` and ``push_fix`` stamp theirs)."""
    if e[1] != AID:
        return (e[0] + dt, *e[1:])
    m = copy.copy(e[2])
    m.t = m.t + dt
    return (e[0] + dt, AID, m)


def imu_sample(e, acc=None, gyro=None):
    a, g = e[2]
    return (e[0], IMU, (a if acc is None else acc, g if gyro is None else gyro))


FAULTS = {
    "imu_value_nan": (lambda ev: [imu_sample(e, acc=np.array([np.nan, 0, 0])) if i == 5000 else e for i, e in enumerate(ev)],
                      "nonfinite", 1),
    "imu_stamp_nan": (lambda ev: [(np.nan, *e[1:]) if i == 5000 else e for i, e in enumerate(ev)], "nonfinite", 1),
    "accelerometer_x1e6": (lambda ev: [imu_sample(e, acc=e[2][0] * 1e6) if i == 5000 else e for i, e in enumerate(ev)],
                           "out_of_range", 1),
    "gyro_plus_50_rad_s": (lambda ev: [imu_sample(e, gyro=e[2][1] + 50.0) if i == 5000 else e for i, e in enumerate(ev)],
                           "out_of_range", 1),
    "dvl_measurement_nan": (lambda ev: [nan_dvl(e) if e[1] == DVL and 60 <= e[0] < 61 else e for e in ev], "nonfinite", 1),
    "every_imu_sample_twice": (lambda ev: [x for e in ev for x in ([e, e] if e[1] == IMU else [e])], "repeated", 12000),
    "fix_1_km_off": (lambda ev: [far_fix(e) if e[1] == AID and type(e[2]).__name__ == "PositionFix" and 60 <= e[0] < 65
                                 else e for e in ev], "refused", 1),
    "dvl_ping_plus_1000": (lambda ev: [fast_dvl(e) if e[1] == DVL and 60 <= e[0] < 61 else e for e in ev],
                           "out_of_range", 1),
    "no_dvl_for_60_s": (lambda ev: [e for e in ev if not (e[1] == DVL and 40 <= e[0] < 100)], "dvl_gaps", 1),
    "clock_1_h_forward_at_60_s": (lambda ev: [shifted(e, 3600.0) if e[0] >= 60 else e for e in ev], "resets", 1),
}


#: Where 1 m of the clean run is more than the data allow: 60 s without the DVL leave the INS
#: and the fixes every 5 s (2 m), which no navigator can beat; measured 1.82 m.
WITHIN_M = {"no_dvl_for_60_s": 2.5}


def nan_dvl(e):
    m = e[2].parts[0] if hasattr(e[2], "parts") else e[2]
    m.z[0] = np.nan
    return e


def fast_dvl(e):
    m = e[2].parts[0] if hasattr(e[2], "parts") else e[2]
    m.z[0] += 1000.0
    return e


def far_fix(e):
    m = copy.copy(e[2])
    m.lat = m.lat + 1000.0 / 6.37e6
    return (e[0], e[1], m)


@pytest.mark.parametrize("fault", list(FAULTS))
def test_each_fault_is_dropped_counted_and_the_run_stays_within_1_m(mission, clean, fault):
    _, setup, start, events = mission
    inject, kind, count = FAULTS[fault]
    epochs, counts = navigate(setup, start, inject(copy.deepcopy(events)))
    assert getattr(counts, kind) == count, (kind, counts)
    final, clean_final = epochs[-1], clean[0][-1]
    assert np.isfinite(final.P).all() and np.isfinite(final.pos).all()
    assert offset_m(final.pos, clean_final.pos) < WITHIN_M.get(fault, 1.0), offset_m(final.pos, clean_final.pos)


def test_an_imu_gap_of_30_s_is_bridged_and_P_covers_the_error(mission, clean):
    """No IMU from 40 to 70 s, the DVL and the aids on: one gap, no epoch lost; the error against
    GT over the gap inside P's 3 sigma, and the run ends within 1 m of the clean one."""
    traj, setup, start, events = mission
    epochs, counts = navigate(setup, start, [e for e in events if not (e[1] == IMU and 40 <= e[0] < 70)])
    assert counts.gaps == 1 and len(epochs) == len(clean[0])
    gt = traj.gt_at_pings
    for e in epochs:
        if 40 <= e.t < 75:
            j = int(np.argmin(np.abs(traj.dvl.epochs - e.t)))
            err = e.v_ned - gt.v_ned[j]
            sd = np.sqrt(np.diag(e.P)[setup.layout["v"]])
            assert (np.abs(err) < 3 * sd + 0.02).all(), (e.t, err, sd)
    assert offset_m(epochs[-1].pos, clean[0][-1].pos) < 1.0
