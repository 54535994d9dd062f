"""Gauss-Markov error model: identification of a known correlation time, cross-validated phi of
real estimators (white LS, a moving-average estimator), and its effect on the filter's NEES."""

import numpy as np

from dvlprob.config import SimConfig
from dvlprob.data.context import Context, build_context
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import simulate_beams
from dvlprob.estimators import LeastSquares
from dvlprob.estimators.gauss_markov import GaussMarkov, GaussMarkovR, identify
from tests.filters import filter_run
from tests.test_ekf import MATCHED, nees_band


def ar1(n, phi, sigma, rng):
    """Stationary first-order Gauss-Markov sequences (n, 3) with lag-1 coefficient phi."""
    e = np.empty((n, 3))
    e[0] = sigma * rng.standard_normal(3)
    w = sigma * np.sqrt(1 - phi**2) * rng.standard_normal((n, 3))
    for k in range(1, n):
        e[k] = phi * e[k - 1] + w[k]
    return e


def test_identify_recovers_a_known_correlation_time():
    rng, tau, dt = np.random.default_rng(0), 20.0, 1.0
    phi = np.exp(-dt / tau)
    errors = [ar1(400, phi, 0.03, rng) for _ in range(11)]
    model = identify(errors, dt)
    np.testing.assert_allclose(model.tau, tau, rtol=0.2)
    np.testing.assert_allclose(model.sigma, 0.03, rtol=0.15)
    white = identify([0.03 * rng.standard_normal((400, 3)) for _ in range(11)], dt)
    assert (np.abs(white.phi) < 0.05).all() and (white.inflation < 1.11).all()


class WindowLS(LeastSquares):
    """LS on the mean of the current and 3 past pings' beams (a known MA(4) error: lag-1
    autocorrelation 3/4), so the cross-validated phi has a value to be checked against."""

    name = "window_ls"

    def predict(self, beams, context=None):
        v, R = super().predict(context.beam_window.mean(1))
        return v, R / 4.0


def training_pings(numbers):
    """Per trajectory a constant velocity, so that a window's error is the beam noise alone."""
    cfg = SimConfig(duration_s=200.0, gt_samples=200, imu_rate_hz=10.0)
    parts = []
    for n in numbers:
        traj = simulate_trajectory(n, cfg)
        v = np.tile(traj.dvl.v.mean(0), (len(traj.dvl.v), 1))
        beams = simulate_beams(v, 0.0, 0.0, 0.02, np.random.default_rng(n))
        parts.append((beams, v, build_context(traj, beams)))
    return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
            Context.concat([p[2] for p in parts]))


def test_cross_validated_phi_of_white_and_correlated_estimators():
    beams, v, context = training_pings(range(1, 7))
    white = GaussMarkovR(lambda: LeastSquares(covariance="propagated"), folds=3, dt=1.0).fit(beams, v, context)
    assert (np.abs(white.model.phi) < 0.1).all(), white.model.phi
    ma = GaussMarkovR(lambda: WindowLS(covariance="propagated"), folds=3, dt=1.0).fit(beams, v, context)
    np.testing.assert_allclose(ma.model.phi, 0.75, atol=0.05)
    _, R = ma.predict(beams[:5], context[:5])
    _, R0 = ma.base.predict(beams[:5], context[:5])
    np.testing.assert_allclose(np.diagonal(R, axis1=1, axis2=2), np.diagonal(R0, axis1=1, axis2=2) * ma.model.inflation)


def test_inflated_r_makes_a_filter_with_correlated_aiding_consistent():
    """Velocity aiding with a Gauss-Markov error (tau 30 s): white R makes the filter
    over-confident (NEES above its band); the inflated R of eq. (2) brings it back."""
    traj = simulate_trajectory(12, SimConfig(seed=3))
    rng = np.random.default_rng(5)
    phi, sigma = np.exp(-1.0 / 30.0), 0.02
    v = traj.dvl.v + ar1(len(traj.dvl.v), phi, sigma, rng)
    white = np.broadcast_to(sigma**2 * np.eye(3), (len(v), 3, 3))
    model = GaussMarkov(sigma=np.full(3, sigma), phi=np.full(3, phi), dt=float(np.diff(traj.dvl.t).mean()))
    inflated = white * model.inflation[None, :, None]
    hi = nees_band(3, 1)[1]
    nees_white = filter_run(traj, v, white, MATCHED)[1]["nees_velocity"]
    nees_inflated = filter_run(traj, v, inflated, MATCHED)[1]["nees_velocity"]
    assert nees_white > hi and nees_inflated < hi, (nees_white, nees_inflated, hi)
    assert abs(np.log(nees_inflated / 3)) < abs(np.log(nees_white / 3))
