"""The fixed-lag smoother (``nav.smoother.FixedLagSmoother``, ``nav.smoother_lag_s``) is the
fixed-interval RTS smoother of the run so far: with a lag longer than the mission it equals
``smooth`` over the whole mission to 1e-12; with a lag of L seconds each epoch equals ``smooth``
over the epochs up to the first one more than L after it, at that epoch; and it holds no more than
the lag's epochs."""

import numpy as np
import pytest

from dvlprob.build import dvl_mount, filter_setup
from dvlprob.config import DVLConfig, EKFConfig, NavConfig, SimConfig
from dvlprob.config.nav import check
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix, simulate_beams
from dvlprob.estimators.ls import LeastSquares
from dvlprob.nav import aiding
from dvlprob.nav.ins import NavState, first_epoch
from dvlprob.nav.measurements import beam_updates
from dvlprob.nav.mission import feed, navigate
from dvlprob.nav.navigator import Navigator
from dvlprob.nav.results import EKFResult
from dvlprob.nav.smoother import FixedLagSmoother, smooth

TOLERANCE = 1e-12
LAG_S = 10.0
#: With position aiding (position a state) and without (position integrated from the smoothed velocity).
SETUPS = {"aided": EKFConfig(update="beams", dvl_states=["scale_factor", "beam_bias"], aiding=["depth", "position_fix"],
                             fix_interval_s=5.0, smoother="rts"),
          "unaided": EKFConfig(smoother="rts")}


@pytest.fixture(scope="module", params=sorted(SETUPS))
def run(request):
    """A 60 s simulated mission through the navigator: its epochs, the layout, the start and the
    simulated aids, with the setup of ``SETUPS``."""
    traj = simulate_trajectory(3, SimConfig(duration_s=60.0, gt_samples=60, seed=2))
    rng = np.random.default_rng(2)
    setup = filter_setup(SETUPS[request.param])
    measurements = beam_updates(*LeastSquares().predict_beams(simulate_beams(traj.dvl.v, 0.005, 0.002, 0.02, rng)),
                                janus_matrix(), dvl_mount(DVLConfig()))
    aids = [m for ms in aiding.simulate(traj.gt_at_pings, setup.aiding, np.random.default_rng(3)) for m in ms]
    start = NavState.from_ground_truth(traj.gt, first_epoch(traj.imu, traj.gt))
    epochs = feed(Navigator(setup.filter(), start, aiding=setup.aiding), traj.imu, traj.dvl.epochs, measurements, aids)
    return request.param, traj, setup, measurements, aids, start, epochs


def lagged(epochs, layout, start, lag_s):
    smoother, out, held = FixedLagSmoother(lag_s, layout, start), [], 0
    for e in epochs:
        out += smoother.push(e)
        held = max(held, len(smoother.window))
    return out + smoother.finish(), held


def close(a, b, key):
    a, b = np.asarray(a), np.asarray(b)
    scale = 6.4e6 if key == "pos" else 1.0  # radians of latitude and longitude: compared in metres
    return np.max(np.abs(a - b)) * scale < TOLERANCE * max(1.0, np.abs(b).max() * scale)


def test_a_lag_beyond_the_mission_is_the_fixed_interval_smoother(run):
    _, traj, setup, *_, start, epochs = run
    full = smooth(EKFResult.of(epochs, setup.layout, start))
    out, _ = lagged(epochs, setup.layout, start, 1e9)
    assert len(out) == len(full.t) > 50
    for key, got in (("pos", [e.pos for e in out]), ("v_ned", [e.v_ned for e in out]), ("C", [e.C for e in out]),
                     ("dvl", [e.dvl for e in out]), ("P", [e.P for e in out])):
        assert close(got, getattr(full, key), key), key


def test_each_epoch_is_smoothed_by_the_data_up_to_its_lag_and_no_more_is_held(run):
    """Epoch k leaves when epoch j, the first more than LAG_S after it, arrives: it is ``smooth``
    of epochs 0..j at k (every epoch tested; position where it is a state). The window never
    holds more than the lag's epochs and the one beyond it."""
    name, traj, setup, *_, start, epochs = run
    out, held = lagged(epochs, setup.layout, start, LAG_S)
    t = np.array([e.t for e in epochs])
    assert len(out) == len(epochs) and held <= LAG_S / np.median(np.diff(t)) + 2
    full = smooth(EKFResult.of(epochs, setup.layout, start))
    moved = 0
    for k, e in enumerate(out):
        later = np.flatnonzero(t - t[k] > LAG_S)
        j = later[0] if later.size else len(t) - 1
        ref = smooth(EKFResult.of(epochs[:j + 1], setup.layout, start))
        keys = ["v_ned", "C", "dvl", "P"] + (["pos"] if name == "aided" else [])
        for key in keys:
            assert close(getattr(e, key), getattr(ref, key)[k], key), (k, key)
        moved = max(moved, np.abs(e.v_ned - full.v_ned[k]).max())
    assert moved > 1e-6  # the lag's estimate is not the whole mission's: the test tells them apart


def test_the_batch_run_with_a_lag_is_the_smoother_fed_its_epochs(run):
    """``navigate`` with ``nav.smoother_lag_s`` gives the fixed-lag smoother's epochs as its
    smoothed solution; without it, the fixed-interval one."""
    name, traj, setup, measurements, aids, start, epochs = run
    lag = filter_setup(SETUPS[name], NavConfig(smoother_lag_s=LAG_S))
    _, sol = navigate(traj, measurements, lag, aids, start)
    out, _ = lagged(epochs, setup.layout, start, LAG_S)
    assert close(sol.v_ned, [e.v_ned for e in out], "v_ned") and close(sol.pos, [e.pos for e in out], "pos")
    _, whole = navigate(traj, measurements, setup, aids, start)
    assert close(whole.v_ned, smooth(EKFResult.of(epochs, setup.layout, start)).v_ned, "v_ned")


def test_the_nav_group_is_checked():
    check(NavConfig(max_delay_s=0.5, smoother_lag_s=30.0))
    with pytest.raises(ValueError, match="nav.max_delay_s"):
        check(NavConfig(max_delay_s=-1.0))
    with pytest.raises(ValueError, match="nav.smoother_lag_s"):
        check(NavConfig(smoother_lag_s=0.0))
