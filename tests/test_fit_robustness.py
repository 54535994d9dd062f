"""A fit never dies on a point it tries (issue 43): a Cholesky that fails at a trial point of
L-BFGS's line search is a rejected step, the line search backs off, and the fit converges; a fit
that cannot go on resumes from its best point with jitter, then falls back to Adam, and says so in
its record; a rejected minibatch is skipped. And the default fits, on data sets unlike A-KIT (other
speeds, hovering, a higher noise, a 3% scale factor, several seeds), end with finite
hyperparameters and a model at least as good as LS on their own test pings."""

import numpy as np
import pytest
import torch

from dvlprob.config import TrainerConfig
from dvlprob.dvl import janus_matrix, least_squares, simulate_beams
from dvlprob.estimators import MOGPR, MOGPRSensor
from dvlprob.estimators.mogpr import fast
from dvlprob.estimators.training import REJECTED_LOSS, fit

LBFGS = TrainerConfig(optimizer="lbfgs", iterations=100)


class Point(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.x = torch.nn.Parameter(torch.zeros(2, dtype=torch.float64))


def test_a_failed_cholesky_at_a_trial_point_is_a_rejected_step():
    """The minimum (4, 4) lies where the "Cholesky" fails (|x| > 3): L-BFGS's trials there are
    rejected, its line search backs off, and it ends inside, at the best point it saw. With an
    infinite loss for a rejected point, torch's line search would have made every parameter NaN."""
    m = Point()

    def loss(_):
        if (m.x.detach().abs() > 3.0).any():
            raise torch.linalg.LinAlgError("linalg.cholesky: The factorization could not be completed because the "
                                           "input is not positive-definite (the leading minor of order 1 ...)")
        return ((m.x - 4.0) ** 2).sum()

    hist = fit(m, loss, LBFGS)
    assert hist.rejected >= 1 and torch.isfinite(m.x).all() and (m.x.detach().abs() <= 3.0).all()
    assert float(loss(None)) == min(x for x in hist.loss if np.isfinite(x)) and float(loss(None)) < 32.0 - 1.0
    assert hist.record()["rejected"] == hist.rejected and REJECTED_LOSS > 1e20


def test_a_fit_that_cannot_go_on_takes_jitter_then_adam_and_records_it(caplog):
    """Every point after the fifth evaluation fails: L-BFGS stops on a rejected trial, resumes from
    its best point after the jitter hook, stops again, and Adam from there cannot go on either: the
    fit ends at the best point seen, with both fallbacks logged and recorded and converged False."""
    m, calls, jittered = Point(), [0], []

    def rosenbrock():
        return (1 - m.x[0]) ** 2 + 100 * (m.x[1] - m.x[0] ** 2) ** 2

    def loss(_):
        calls[0] += 1
        if calls[0] > 5:
            raise torch.linalg.LinAlgError("not positive-definite")
        return rosenbrock()

    hist = fit(m, loss, LBFGS, jitter=lambda: jittered.append(True))
    record = hist.record()
    assert jittered == [True] and record["fallback"] == ["jitter", "adam"] and record["converged"] is False
    assert torch.isfinite(m.x).all() and abs(float(rosenbrock()) - record["loss"]) < 1e-12 and record["loss"] < 1.0
    assert "resumes from the best point" in caplog.text and "Adam from its best point" in caplog.text


def test_a_rejected_minibatch_is_skipped():
    """Adam over minibatches (BeamsNet's loop): a batch whose loss is NaN is skipped and counted."""
    w = torch.nn.Linear(1, 1, bias=False)
    x = torch.linspace(-1, 1, 64)[:, None]
    y = 3.0 * x
    y[5] = float("nan")
    hist = fit(w, lambda b: ((w(b[0]) - b[1]) ** 2).mean(), TrainerConfig(lr=0.05, iterations=60, batch_size=8,
                                                                          val_fraction=0.0), data=(x, y))
    assert hist.rejected == 60 and abs(float(w.weight) - 3.0) < 0.05  # one batch of eight per epoch


def test_a_gp_fit_survives_a_failed_factorisation_at_its_trial_points(monkeypatch):
    """MOGPRSensor's default fit (L-BFGS on the fast NLL) where the Cholesky of its 4th and 9th
    factorisations fails, as the line search's trial points of a held-out set did: it completes,
    the steps are rejected, and it beats LS."""
    real, calls = fast.Direct.__init__, [0]

    def failing(self, *args, **kwargs):
        calls[0] += 1
        if calls[0] in (4, 9):
            raise torch.linalg.LinAlgError("linalg.cholesky: not positive-definite (the leading minor of order 1)")
        real(self, *args, **kwargs)

    monkeypatch.setattr(fast.Direct, "__init__", failing)
    train, test = speed_set(np.random.default_rng(0), 0.8, 2.2, 0.02, 0.01, 300)
    sensor = MOGPRSensor(cache_rank=0).fit(*train)
    assert sensor.training["rejected"] + (sensor.training["start"] or {}).get("rejected", 0) >= 1
    assert all(torch.isfinite(p).all() for p in sensor.model.parameters())
    assert rmse(sensor, test) < rmse_ls(test)


def speed_set(rng, lo: float, hi: float, noise: float, scale: float, n: int):
    """Train and test pings of a vehicle at forward speeds in [lo, hi] m/s (a hover about 0 when
    hi is 0.2), eq. (7) beams with a 1 cm/s bias, ``scale`` and ``noise``; the test pings its own draws."""
    def pings(m):
        v = np.column_stack([rng.uniform(lo, hi, m), rng.normal(0, 0.3 * max(hi, 0.2), m), rng.normal(0, 0.05, m)])
        return simulate_beams(v, 0.01, scale, noise, rng), v
    return pings(n), pings(n)


def rmse(model, test) -> float:
    return float(np.sqrt(np.mean((model.predict(test[0])[0] - test[1]) ** 2)))


def rmse_ls(test) -> float:
    return float(np.sqrt(np.mean((least_squares(test[0], janus_matrix()).velocity - test[1]) ** 2)))


#: Data sets unlike A-KIT's survey at 1-2.5 m/s with 2 cm/s beam noise and a 1% scale factor.
SETS = {"slow": (0.2, 0.8, 0.02, 0.01), "hover": (-0.2, 0.2, 0.02, 0.01), "noisy": (0.8, 2.2, 0.05, 0.01),
        "scale_3pct": (0.8, 2.2, 0.02, 0.03)}


@pytest.mark.parametrize("model", ["mogpr_sensor", "mogpr"])
@pytest.mark.parametrize("name", sorted(SETS))
def test_default_fits_on_sets_unlike_akit_end_finite_and_at_least_as_good_as_ls(name, model):
    for seed in (0, 1, 2):
        train, test = speed_set(np.random.default_rng(seed), *SETS[name], 400)
        est = (MOGPRSensor(cache_rank=0) if model == "mogpr_sensor" else MOGPR()).fit(*train)
        assert all(torch.isfinite(p).all() for p in est.model.parameters()), (name, seed, est.training)
        assert rmse(est, test) <= rmse_ls(test) * 1.0 + 1e-12, (name, seed, rmse(est, test), rmse_ls(test), est.training)
