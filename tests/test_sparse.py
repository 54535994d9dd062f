"""Sparse inference (SGPR, SVGP) against the exact GP and gpytorch's own SGPR and SVGP: the bound,
its gradients, the posterior, save/load, and the choice of inference."""

import copy
import io

import gpytorch
import numpy as np
import pytest
import torch

from dvlprob.config import MOGPRConfig, MOGPRSensorConfig, TrainerConfig
from dvlprob.estimators import MOGPR, MOGPRSensor
from dvlprob.estimators.mogpr import gp, sparse
from dvlprob.estimators.mogpr.cache import cross_kernel
from dvlprob.estimators.mogpr.fast import CrossKernel, ExactNLL, Workspace
from dvlprob.estimators.mogpr.model import LinearMean, flat_hyperparameters, noise_variances
from tests.sensor_data import MISSION_S, constant_error_missions, missions, toy

#: One xdist worker runs this module and test_mogpr_sensor.py: the trained sensors they share are made once.
pytestmark = pytest.mark.xdist_group("sensors")

KERNELS = ["rbf", "matern32", "rq"]
DT = torch.float64


def data(n=60, seed=0):
    g = torch.Generator().manual_seed(seed)
    X = torch.randn(n, 3, generator=g, dtype=DT)
    f = torch.sin(X[:, :1]) + 0.5 * X[:, 1:2] * X[:, 2:3]
    Y = torch.cat([f, -f, 0.5 * f, f + X[:, :1]], 1) + 0.1 * torch.randn(n, 4, generator=g, dtype=DT)
    return X, Y


def model(X, Y, noise, inference, inducing=None, m=None):
    """A 4-output model with non-default hyperparameters (ARD, distinct per term) and, for
    per_task noise, distinct noise per output."""
    cfg = MOGPRSensorConfig(noise=noise, inference=inference, inducing=m or len(X))
    mean = LinearMean(0.1 * torch.ones(4, 3, dtype=DT), torch.zeros(4, dtype=DT))
    mdl = gp.build_model(X, Y, mean, cfg, "residual", inference, inducing)
    with torch.no_grad():
        for i, term in enumerate(mdl.kernel.kernels):
            term.base_kernel.lengthscale = torch.tensor([[0.8 + 0.3 * i, 1.5, 2.0 - 0.4 * i]], dtype=DT)
            term.outputscale = 0.3 + 0.2 * i
        if noise == "per_task":
            mdl.likelihood.task_noises = torch.tensor([0.01, 0.02, 0.05, 0.1], dtype=DT)
    return mdl, cfg


@pytest.mark.parametrize("noise", ["shared", "per_task"])
def test_sgpr_with_the_training_inputs_as_inducing_points_is_the_exact_gp(noise):
    """Z = X: Q = K, so the collapsed bound is the exact marginal likelihood (value and gradients,
    against plain gpytorch) and the SGPR posterior is the exact one (mean, variance, mean
    Jacobian and the GLS basis mean), to 1e-5 relative."""
    X, Y = data()
    mdl, cfg = model(X, Y, noise, "sgpr")
    params = [p for n, p in mdl.named_parameters() if p.requires_grad and "inducing" not in n]
    exact = gp.gpytorch_loss(mdl)
    g_exact = torch.autograd.grad(exact, params)
    bound = sparse.sgpr_loss(mdl, KERNELS)
    g_bound = torch.autograd.grad(bound, params)
    assert float(bound.detach()) == pytest.approx(float(exact.detach()), rel=1e-5)
    for a, b in zip(g_bound, g_exact):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-5, atol=1e-8)
    Xs = np.random.default_rng(5).normal(size=(9, 3)) * 1.5
    for basis_mean in (False, True):
        e = gp.posterior(copy.deepcopy(mdl), cfg, "exact", basis_mean=basis_mean)
        s = gp.posterior(copy.deepcopy(mdl), cfg, "sgpr", basis_mean=basis_mean)
        for a, b in zip(s.predict_with_jacobian(Xs), e.predict_with_jacobian(Xs)):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize("noise", ["shared", "per_task"])
def test_sgpr_bound_and_posterior_match_gpytorch_inducing_point_kernel(noise):
    """Z != X: per output, gpytorch's SGPR (InducingPointKernel, ExactMarginalLogLikelihood) gives
    the same bound; its posterior mean (without the FITC-style diagonal correction of the
    training covariance) is ours, and its variance plus the Nystrom residual k** - Q** is ours."""
    X, Y = data(80, seed=1)
    Z = sparse.kmeans(X, 12, seed=0) + 0.05
    mdl, cfg = model(X, Y, noise, "sgpr", inducing=Z, m=12)
    ours = float(sparse.sgpr_loss(mdl, KERNELS).detach())
    post = gp.posterior(copy.deepcopy(mdl), cfg, "sgpr")
    Xs = torch.randn(7, 3, generator=torch.Generator().manual_seed(2), dtype=DT)
    mean, var = post.predict(Xs.numpy(), predictive=False)
    noise_t = noise_variances(mdl.likelihood).detach()
    R = (Y - mdl.mean_module(X)).detach()
    spec = post.spec
    Qss = (cross_kernel(spec, Xs, Z) * torch.linalg.solve(cross_kernel(spec, Z, Z), cross_kernel(spec, Z, Xs)).T).sum(1)
    resid = post.prior_var - Qss

    class SGPR(gpytorch.models.ExactGP):
        def __init__(self, lik, kernel):
            super().__init__(X, R[:, j], lik)
            self.kernel = kernel

        def forward(self, x):
            return gpytorch.distributions.MultivariateNormal(torch.zeros(len(x), dtype=DT), self.kernel(x))

    total = 0.0
    for j in range(4):
        lik = gpytorch.likelihoods.GaussianLikelihood().to(DT)
        lik.noise = noise_t[j]
        ref = SGPR(lik, gpytorch.kernels.InducingPointKernel(copy.deepcopy(mdl.kernel), Z.clone(), lik)).to(DT)
        ref.train()
        total += float(gpytorch.mlls.ExactMarginalLogLikelihood(lik, ref)(ref(X), R[:, j]).detach())
        ref.eval()
        with torch.no_grad(), gpytorch.settings.sgpr_diagonal_correction(False):
            pred = ref(Xs)
        lin = (Xs @ mdl.mean_module.A.T + mdl.mean_module.c)[:, j]
        np.testing.assert_allclose(mean[:, j], (pred.mean + lin).numpy(), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(var[:, j], (pred.variance + resid).numpy(), rtol=1e-5, atol=1e-9)
    assert ours == pytest.approx(-total / 4, rel=1e-8)


def test_cross_kernel_gradients_match_finite_differences():
    """fast.CrossKernel: value = the gpytorch kernel; analytic gradients w.r.t. the inducing
    points and every hyperparameter = torch.autograd.gradcheck's finite differences."""
    X, Y = data(7)
    mdl, _ = model(X, Y, "shared", "sgpr", inducing=sparse.kmeans(X, 5, 0) + 0.1, m=5)
    Z = mdl.inducing_points.detach().clone().requires_grad_()
    hyper = [h.detach().clone().requires_grad_() for h in flat_hyperparameters(mdl, KERNELS)]
    ws = Workspace(len(X), DT, cols=len(Z))
    K = CrossKernel.apply(X, Z, tuple(KERNELS), ws, *hyper)
    np.testing.assert_allclose(K.detach().numpy(), mdl.kernel(X, Z).to_dense().detach().numpy(), rtol=1e-12)
    assert torch.autograd.gradcheck(lambda z, *h: CrossKernel.apply(X, z, tuple(KERNELS), ws, *h), (Z, *hyper))


def test_kmeans_finds_separated_clusters():
    g = torch.Generator().manual_seed(0)
    centres = torch.tensor([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, 5.0]], dtype=DT)
    X = (centres[:, None, :] + 0.1 * torch.randn(4, 50, 3, generator=g, dtype=DT)).reshape(-1, 3)
    Z = sparse.kmeans(X, 4, seed=1)
    assert torch.cdist(Z, centres).min(0).values.max() < 0.05
    assert torch.equal(sparse.kmeans(X[:3], 10, seed=0), X[:3])  # m >= n: the inputs themselves


def test_svgp_posterior_cache_is_gpytorchs_prediction():
    """The precomputed SVGP posterior (SparsePosterior.svgp) = gpytorch's own predictive mean and
    latent variance of the trained IndependentMultitaskVariationalStrategy model."""
    X, Y = data(120, seed=2)
    mdl, cfg = model(X, Y, "per_task", "svgp", m=16)
    cfg.trainer = TrainerConfig(iterations=3, batch_size=40, lr=0.05)
    gp.train(mdl, cfg, "svgp")
    post = gp.posterior(mdl, cfg, "svgp")
    Xs = torch.randn(6, 3, generator=torch.Generator().manual_seed(4), dtype=DT)
    mdl.svgp.eval()
    with torch.no_grad():
        ref = mdl.svgp(Xs)
    mean, var = post.predict(Xs.numpy(), predictive=False)
    np.testing.assert_allclose(mean, ref.mean.numpy(), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(var, ref.variance.numpy(), rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize("inference", ["sgpr", "svgp"])
@pytest.mark.parametrize("cls", [MOGPRSensor, MOGPR])
def test_sparse_estimators_save_and_load(cls, inference):
    """A trained sparse model round-trips through save/load (its inference, inducing points and
    variational state included) and predicts the same."""
    beams, v = toy(300)
    trainer = TrainerConfig(iterations=3, batch_size=100 if inference == "svgp" else None)
    est = cls(inference=inference, inducing=20, trainer=trainer).fit(beams, v)
    assert est.inference == inference
    buf = io.BytesIO()
    est.save(buf)
    buf.seek(0)
    loaded = cls().load(buf)
    assert loaded.inference == inference and loaded.cfg.inducing == 20
    test_beams, _ = toy(40, seed=1)
    for a, b in zip(est.predict(test_beams), loaded.predict(test_beams)):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)


def test_sparse_sensor_is_as_accurate_as_the_exact_one():
    """n = 1000 simulated pings with a bias and a 1% scale factor: SGPR with 64 inducing points
    is within 3% of the exact sensor's velocity RMSE, and both are calibrated."""
    beams, v = toy(1000)
    test_beams, test_v = toy(500, seed=7)
    rmse, cover = {}, {}
    for inference in ("exact", "sgpr"):
        cfg = MOGPRSensorConfig(inference=inference, inducing=64, cache_rank=0, trainer=TrainerConfig(iterations=30))
        v_hat, cov = MOGPRSensor(**vars(cfg)).fit(beams, v).predict(test_beams)
        err = v_hat - test_v
        rmse[inference] = np.sqrt((err ** 2).sum(1).mean())
        cover[inference] = (np.abs(err) < 2 * np.sqrt(np.diagonal(cov, 0, 1, 2))).mean(0)
    assert rmse["sgpr"] <= 1.03 * rmse["exact"]
    for c in cover.values():
        assert ((c > 0.9) & (c < 0.99)).all()


def test_inference_choice():
    """auto: exact up to EXACT_MAX_N, SGPR above, SVGP when n m passes SGPR_MAX_NM; unknown
    names and an empty inducing set are errors naming the config key (the schema's check)."""
    cfg = MOGPRConfig()
    assert gp.inference_for(cfg, gp.EXACT_MAX_N) == "exact"
    assert gp.inference_for(cfg, gp.EXACT_MAX_N + 1) == "sgpr"
    assert gp.inference_for(cfg, gp.SGPR_MAX_NM // cfg.inducing + 1) == "svgp"
    assert gp.inference_for(MOGPRConfig(inference="exact"), 10**6) == "exact"
    assert gp.inference_for(MOGPRConfig(inference="sparse"), 100) == "sgpr"
    with pytest.raises(ValueError, match="estimator.inference"):
        MOGPRConfig(inference="nystrom").check()
    with pytest.raises(ValueError, match="estimator.inducing"):
        MOGPRConfig(inference="sparse", inducing=0).check()


@pytest.mark.parametrize("keep", [[True, True, True], [True, False, True], [False, False, False]])
def test_selection_bound_of_a_term_subset(keep):
    """``sparse.spec_nll``, the objective of term selection under SGPR: with Z = X it is the
    exact NLL (``fast.ExactNLL``) of the kept terms; with no term left it is the white-noise
    NLL, ``1/2 sum (r^2 / s + log 2 pi s)``, on any inducing points. Differentiable in the
    (shared) noise."""
    X, Y = data()
    mdl, _ = model(X, Y, "shared", "sgpr")
    with torch.no_grad():
        R = Y - mdl.mean_module(X)
    noise = noise_variances(mdl.likelihood).detach().requires_grad_()
    spec = gp.kernel_spec(mdl, KERNELS, keep)
    nll = sparse.spec_nll(X, R, X, spec)(noise, True)
    kinds = tuple(k for k, kept in zip(KERNELS, keep) if kept)
    hyper = [h.detach() for h in flat_hyperparameters(mdl, KERNELS, keep)]
    exact = ExactNLL.apply(X, R, noise, True, kinds, Workspace(len(X)), *hyper)
    assert float(nll.detach()) == pytest.approx(float(exact.detach()), rel=1e-9)
    (g,), (g_exact,) = torch.autograd.grad(nll, noise), torch.autograd.grad(exact, noise)
    assert float(g.sum()) == pytest.approx(float(g_exact.sum()), rel=1e-6)  # shared: one noise, expanded
    if not any(keep):
        s = float(noise[0].detach())
        white = 0.5 * float((R**2).sum() / s + R.numel() * np.log(2 * np.pi * s))
        assert float(sparse.spec_nll(X, R, X[:5], spec)(noise, True).detach()) == pytest.approx(white, rel=1e-12)


def test_sparse_sensor_drops_the_terms_a_constant_error_does_not_need(constant_error_sensor):
    """A constant beam error (scale 0, one bias): under SGPR, term selection on the collapsed
    bound drops every kernel term and the scale factor as the exact model's does, so the two
    sensors predict the same (weighted LS on the beams less one GLS bias); without selection
    the sparse sensor keeps all three terms."""
    beams, v = constant_error_missions()
    cfg = lambda selection="bic": MOGPRSensorConfig(  # noqa: E731
        inference="sgpr", inducing=64, cache_rank=0, term_selection=selection)
    sparse_sel, exact_sel = MOGPRSensor(**vars(cfg())).fit(beams, v), constant_error_sensor
    assert sparse_sel.describe()["kernels_kept"] == [] == exact_sel.describe()["kernels_kept"]
    assert MOGPRSensor(**vars(cfg("none"))).fit(beams, v).kept.all()
    test_beams = missions([7, 8], (1.0, 2.5), duration=MISSION_S)[0]
    (v_s, cov_s), (v_e, cov_e) = sparse_sel.predict(test_beams), exact_sel.predict(test_beams)
    # the same model; the noise each refits differs by the trained starting point
    np.testing.assert_allclose(v_s, v_e, atol=2e-5)
    np.testing.assert_allclose(cov_s, cov_e, rtol=0.02)


def test_selection_bound_stays_a_bound_when_k_mm_is_ill_conditioned():
    """One smooth term left (RBF, lengthscale 10 on unit-scale inputs) makes K_mm nearly singular:
    forming ``P P^T`` as ``L^-1 (K_mn K_nm) L^-T`` then leaves ``I + P P^T / sigma^2`` indefinite
    (its Cholesky fails on this case); ``spec_nll`` forms it as a Gram matrix, and its value is
    the bound it should be: at or above the exact NLL, and close to it for so smooth a kernel."""
    g = torch.Generator().manual_seed(0)
    X = torch.randn(400, 3, generator=g, dtype=DT)
    R = 0.1 * torch.randn(400, 4, generator=g, dtype=DT)
    Z = X[torch.randperm(400, generator=g)[:60]]
    ls, noise = torch.full((1, 3), 10.0, dtype=DT), torch.full((4,), 0.01, dtype=DT)
    spec = [("rbf", ls, 1.0, None)]
    bound = float(sparse.spec_nll(X, R, Z, spec)(noise, True))
    exact = float(ExactNLL.apply(X, R, noise, True, ("rbf",), Workspace(len(X)), ls, torch.tensor(1.0, dtype=DT)))
    assert np.isfinite(bound) and 0.0 <= bound - exact < 1e-6 * abs(exact), (bound, exact)
