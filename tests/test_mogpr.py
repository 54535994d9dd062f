"""MOGPR: the fast exact path against plain gpytorch, the prediction cache against the exact
posterior, training from the documented initialisation, and distribution shift."""

import gpytorch
import numpy as np
import pytest
import torch

from dvlprob.config import MOGPRConfig, SimConfig, TrainerConfig
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix, least_squares, simulate_beams
from dvlprob.estimators import MOGPR
from dvlprob.estimators.mogpr import gp

RTOL = 1e-6


def toy(n, seed=0, speed=(1.0, 2.5)):
    rng = np.random.default_rng(seed)
    v = np.column_stack([rng.uniform(*speed, n), rng.normal(0, 0.3, n), rng.normal(0, 0.05, n)])
    return simulate_beams(v, 0.011, 0.0, 0.02, rng), v


def model_for(cfg, n=60, perturb=0.3):
    beams, v = toy(n)
    est = MOGPR(**vars(cfg))
    est._standardize(beams, v)
    model = est.build_model(torch.as_tensor(est._x(beams)), torch.as_tensor((v - est.y_mean) / est.y_std))
    with torch.no_grad():  # away from the initial values, so every gradient is generic
        g = torch.Generator().manual_seed(1)
        for p in model.parameters():
            if p.requires_grad:
                p.add_(perturb * torch.randn(p.shape, generator=g, dtype=p.dtype))
    return est, model


@pytest.mark.parametrize("noise", ["shared", "per_task"])
@pytest.mark.parametrize("mean,ard,kernels", [("zero", True, ["rbf", "matern32", "rq"]),
                                              ("ls", True, ["rbf", "matern32", "rq"]),
                                              ("zero", False, ["rq"]), ("ls", False, ["rbf", "matern32"])])
def test_fast_nll_and_gradients_match_gpytorch(noise, mean, ard, kernels):
    est, model = model_for(MOGPRConfig(noise=noise, mean=mean, ard=ard, kernels=kernels))
    params = [p for p in model.parameters() if p.requires_grad]
    ref = gp.gpytorch_loss(model)
    ref_grads = torch.autograd.grad(ref, params)
    fast = gp.fast_nll(model, kernels)
    fast_grads = torch.autograd.grad(fast, params)
    assert float(fast.detach()) == pytest.approx(float(ref.detach()), rel=RTOL)
    for (name, _), a, b in zip([(n, p) for n, p in model.named_parameters() if p.requires_grad], ref_grads, fast_grads):
        np.testing.assert_allclose(b.numpy(), a.numpy(), rtol=RTOL, atol=RTOL * float(a.abs().max()), err_msg=name)


def test_index_kernel_is_the_identity_and_not_trained():
    est, model = model_for(MOGPRConfig())
    task = model.covar_module.task_covar_module
    np.testing.assert_allclose(task.covar_matrix.to_dense().detach().numpy(), np.eye(3), atol=1e-12)
    assert not task.covar_factor.requires_grad and not task.raw_var.requires_grad


def reference_prediction(est, beams):
    model = est.model
    model.eval()
    with torch.no_grad(), gpytorch.settings.max_cholesky_size(10**7), gpytorch.settings.fast_pred_var(False):
        f = model(torch.as_tensor(est._x(beams)))
        y = model.likelihood(f)
    scale = est.y_std**2
    return f.mean.numpy() * est.y_std + est.y_mean, f.variance.numpy() * scale, y.variance.numpy() * scale


@pytest.mark.parametrize("noise", ["shared", "per_task"])
def test_exact_predictions_match_gpytorch(noise):
    beams, v = toy(120)
    test_beams, _ = toy(30, seed=5)
    est = MOGPR(noise=noise, mean="ls", cache_rank=0, trainer=TrainerConfig(iterations=15)).fit(beams, v)
    mean, lat, pred = reference_prediction(est, test_beams)
    m, cov_pred = est.predict(test_beams)
    est.cfg.covariance = "latent"
    _, cov_lat = est.predict(test_beams)
    np.testing.assert_allclose(m, mean, rtol=RTOL, atol=1e-9)
    np.testing.assert_allclose(np.diagonal(cov_lat, axis1=1, axis2=2), lat, rtol=RTOL)
    np.testing.assert_allclose(np.diagonal(cov_pred, axis1=1, axis2=2), pred, rtol=RTOL)
    assert (cov_pred[:, [0, 0, 1], [1, 2, 2]] == 0).all()  # B = I: independent outputs


def test_cached_variance_bounds_and_approaches_the_exact_one():
    beams, v = toy(600)
    test_beams, _ = toy(100, seed=7)
    est = MOGPR(cache_rank=0, covariance="latent", trainer=TrainerConfig(iterations=30)).fit(beams, v)
    exact = np.diagonal(est.predict(test_beams)[1], axis1=1, axis2=2)
    errors = []
    for rank in (32, 128):
        est.cfg.cache_rank = rank
        est.build_cache()
        mean, cov = est.predict(test_beams)
        cached = np.diagonal(cov, axis1=1, axis2=2)
        assert (cached >= exact * (1 - 1e-3)).all()  # an upper bound, to the eigenpairs' accuracy
        errors.append(np.max(cached / exact - 1))
    assert errors[1] < errors[0] and errors[1] < 0.05, errors


def akit_pings(root, numbers, every=1):
    from dvlprob.data.akit import load_trajectory

    trajs = [load_trajectory(root, n) for n in numbers]
    beams = np.concatenate([simulate_beams(t.dvl.v, 0.011, 0.0, 0.02, np.random.default_rng([1, 0, t.number]))
                            for t in trajs])
    return beams[::every], np.concatenate([t.dvl.v for t in trajs])[::every]


@pytest.fixture(scope="module")
def every_ninth(akit_root):
    """A-KIT 1-11, every 9th ping (n = 489): the pings, and per mean the default fit from the
    documented init alone (L-BFGS; ``start_pings`` is above n / 2, so no subset start)."""
    beams, v = akit_pings(akit_root, range(1, 12), every=9)
    return beams, v, {mean: MOGPR(mean=mean, cache_rank=0).fit(beams, v) for mean in ("zero", "ls")}


#: The tests of ``every_ninth`` share one xdist worker, so that its fits are made once.
SHARES_EVERY_NINTH = pytest.mark.xdist_group("every_ninth")


@pytest.mark.slow
@SHARES_EVERY_NINTH
@pytest.mark.parametrize("mean", ["zero", "ls"])
def test_fifty_adam_steps_from_the_documented_init_reach_the_converged_loss(every_ninth, mean):
    """The paper's fit, 50 Adam steps, from ``gp.INIT`` ends within 0.02 per target of L-BFGS's
    converged loss (measured: -0.6009 against -0.6173 with the zero mean, where 200 Adam steps reach
    -0.6079; -0.6576 against -0.6586 with the LS mean, where L-BFGS stops on its 100 iterations),
    and the noise far below gpytorch's default 0.69 (where 50 steps from gpytorch's init leave it)."""
    beams, v, lbfgs = every_ninth
    adam = MOGPR(mean=mean, cache_rank=0, trainer=TrainerConfig(iterations=50)).fit(beams, v)
    assert lbfgs[mean].training["start"] is None and lbfgs[mean].training["optimizer"] == "lbfgs"
    assert adam.history.loss[-1] < lbfgs[mean].training["loss"] + 0.02, (adam.history.loss[-1], lbfgs[mean].training)
    assert float(adam.model.likelihood.noise.detach()) < 0.1


@pytest.mark.slow
@SHARES_EVERY_NINTH
def test_a_start_on_every_second_ping_converges_to_the_cold_fits_loss(every_ninth):
    """With ``start_pings`` 240 the fit first converges on every 2nd ping (n // 240), then on all:
    to the loss of the fit from the documented init within 1e-3 relative (measured 3e-4; the
    optimum is flat), in at most 1/4 of its factorisations on all n (measured 14 against 92), the
    noise where the cold fit's is (measured 4.17e-3 and 4.17e-3), and its record says so."""
    beams, v, lbfgs = every_ninth
    cold = lbfgs["zero"].training
    started = MOGPR(cache_rank=0, start_pings=240).fit(beams, v)
    rec = started.training
    assert rec["start"]["every"] == 2 and rec["start"]["converged"] and rec["converged"], rec
    assert abs(rec["loss"] / cold["loss"] - 1) < 1e-3, (rec, cold)
    assert rec["factorisations"] <= cold["factorisations"] / 4, (rec, cold)
    noise = [float(e.model.likelihood.noise.detach()) for e in (started, lbfgs["zero"])]
    assert abs(noise[0] / noise[1] - 1) < 0.05, noise
    assert rec["seconds"] >= rec["start"]["seconds"] > 0


def test_mogpr_beats_ls_on_real_data_and_round_trips(akit_root, tmp_path):
    """The default MOGPR on every 18th ping of A-KIT 1-11 (n = 245; the fit converges in 1.7 s):
    its RMSE on 12 and 13 is 0.85x LS's (0.84x at every 6th ping, n = 734, 20 s), its 2-sigma
    band covers 95% of the errors, and it saves and loads."""
    beams, v = akit_pings(akit_root, range(1, 12), every=18)
    test_beams, test_v = akit_pings(akit_root, [12, 13])
    est = MOGPR().fit(beams, v)
    mean, cov = est.predict(test_beams)
    ls = least_squares(test_beams, janus_matrix()).velocity
    rmse = lambda e: np.sqrt(np.mean(np.sum(e**2, 1)))  # noqa: E731
    assert rmse(mean - test_v) < 0.9 * rmse(ls - test_v)
    sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    coverage = np.mean(np.abs(mean - test_v) <= 2 * sd, axis=0)
    assert (coverage > 0.85).all(), coverage
    est.save(tmp_path / "mogpr.pt")
    loaded = MOGPR().load(tmp_path / "mogpr.pt")  # torch.load(weights_only=True)
    m2, c2 = loaded.predict(test_beams)
    np.testing.assert_allclose(m2, mean, rtol=1e-10)
    np.testing.assert_allclose(c2, cov, rtol=1e-8)


def test_distribution_shift_ls_mean_falls_back_to_ls():
    """Trained on slow simulated missions (1.0-1.4 m/s), tested on fast ones (2.1-2.5 m/s): the
    LS-mean GP with a local residual kernel stays within 5% of LS; the zero-mean GP reverts
    towards its prior mean and is many times worse."""
    def pings(numbers, speed):
        cfg = SimConfig(speed_min=speed[0], speed_max=speed[1], duration_s=200.0, gt_samples=200)
        v = np.concatenate([simulate_trajectory(n, cfg).dvl.v for n in numbers])
        return simulate_beams(v, 0.011, 0.0, 0.02, np.random.default_rng(numbers[0])), v

    train_b, train_v = pings([1, 2, 3, 4], (1.0, 1.4))
    test_b, test_v = pings([5, 6], (2.1, 2.5))
    rmse = lambda e: np.sqrt(np.mean(np.sum(e**2, 1)))  # noqa: E731
    ls = rmse(least_squares(test_b, janus_matrix()).velocity - test_v)
    local_ls = MOGPR(mean="ls", noise="shared", max_lengthscale=1.0).fit(train_b, train_v)
    zero = MOGPR(mean="zero", noise="shared").fit(train_b, train_v)
    assert rmse(local_ls.predict(test_b)[0] - test_v) < 1.05 * ls
    assert rmse(zero.predict(test_b)[0] - test_v) > 3 * ls


def test_bad_kernel_config_is_a_clear_error():
    with pytest.raises(ValueError, match="estimator.kernels"):
        MOGPR(kernels=["rbf", "linear"]).fit(*toy(20))
    with pytest.raises(ValueError, match="estimator.kernels"):
        MOGPR(kernels=[]).fit(*toy(20))
