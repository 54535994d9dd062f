"""MOGPRSensor: the forward error model's posterior against analytic references, recovery of a
known beam error, no shrinkage off the training speeds, missing beams, save/load."""

import numpy as np
import pytest
import torch

from dvlprob.config import MOGPRSensorConfig, TrainerConfig
from dvlprob.dvl import janus_matrix, least_squares, simulate_beams
from dvlprob.estimators import MOGPRSensor
from dvlprob.estimators.mogpr import fast, gp, transfer
from dvlprob.estimators.mogpr.cache import PosteriorCache, cross_kernel, supported_weights
from dvlprob.metrics import coverage_by_speed
from tests.sensor_data import BIAS, MISSION_S, MISSIONS, SCALE, constant_error_missions, missions, oracle, toy

#: One xdist worker runs this module and test_sparse.py: the trained sensors they share are made once.
pytestmark = pytest.mark.xdist_group("sensors")


def trained(n=300, iterations=30, **kw):
    beams, v = toy(n)
    return MOGPRSensor(cache_rank=0, trainer=TrainerConfig(iterations=iterations), **kw).fit(beams, v)


@pytest.mark.parametrize("linear_mean", ["per_beam", "common"])
def test_basis_mean_posterior_is_the_gp_with_a_vague_linear_prior(linear_mean):
    """R&W sec. 2.7: explicit basis h(x) = [x, 1] with a vague prior is the limit of a GP with
    kernel k + b^2 h^T h as b -> infinity; compare mean and variance with that GP, solved directly.
    With weights common to the beams (eq. (eqn:7)) the four outputs share the prior on them, so
    the reference is one GP over all outputs: blockdiag(K + s I) + b^2 Phi Phi^T, Phi_t = H G_t."""
    est = trained(n=80, iterations=10, linear_mean=linear_mean)
    cache, spec = est.cache, est.cache.spec
    X, Y = est.model.train_inputs[0], est.model.train_targets
    Xs = torch.as_tensor(np.random.default_rng(3).normal(size=(15, 3)) * 2.0)
    H, Hs = (torch.cat([A, torch.ones(len(A), 1, dtype=A.dtype)], 1) for A in (X, Xs))
    n, t = Y.shape
    shared = est.shared_basis()
    if shared is None:  # independent weights per output: the block-diagonal case of the same reference
        G, o = torch.eye(4 * t, dtype=X.dtype).reshape(t, 4, 4 * t), torch.zeros(t, dtype=X.dtype)
    else:
        G, o = shared
    b2 = 1e6 / float(G.abs().max()) ** 2  # vague, yet S stays well enough conditioned for the solve
    Phi, Phis = torch.cat([H @ G_t for G_t in G]), torch.cat([Hs @ G_t for G_t in G])  # (t n, q), (t m, q)
    S = torch.block_diag(*[cross_kernel(spec, X, X) + float(cache.noise[j]) * torch.eye(n, dtype=X.dtype)
                           for j in range(t)]) + b2 * Phi @ Phi.T
    Ks = torch.block_diag(*[cross_kernel(spec, Xs, X)] * t) + b2 * Phis @ Phi.T
    mean = (Ks @ torch.linalg.solve(S, (Y - o).T.reshape(-1))).reshape(t, -1).T + o
    prior = torch.diagonal(cross_kernel(spec, Xs, Xs)).repeat(t) + b2 * (Phis ** 2).sum(1)
    var = (prior - (Ks * torch.linalg.solve(S, Ks.T).T).sum(1)).reshape(t, -1).T
    m, v = cache.predict(Xs.numpy(), predictive=False)
    np.testing.assert_allclose(m, mean.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(v, var.numpy(), rtol=1e-3, atol=1e-6)


def test_mean_jacobian_matches_finite_differences_and_the_plain_posterior():
    est = trained(n=200, iterations=20, kernels=["rbf", "matern32", "rq"])
    cache = est.cache
    Xs = np.random.default_rng(4).normal(size=(6, 3))
    mean, var, jac = cache.predict_with_jacobian(Xs)
    m_ref, v_ref = cache.predict(Xs, predictive=False)
    np.testing.assert_allclose(mean, m_ref, rtol=1e-12)
    np.testing.assert_allclose(cache.mean(Xs), m_ref, rtol=1e-12)
    np.testing.assert_allclose(var, v_ref, rtol=1e-10)
    h = 1e-6
    for d in range(3):
        e = np.zeros(3)
        e[d] = h
        fd = (cache.predict(Xs + e, False)[0] - cache.predict(Xs - e, False)[0]) / (2 * h)
        np.testing.assert_allclose(jac[:, :, d], fd, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("noise,missing,downdate", [("per_task", 0.0, False), ("per_task", 0.3, False),
                                                    ("shared", 0.3, False), ("shared", 0.05, True)])
def test_fast_nll_matches_gpytorch_on_the_sensor_model(noise, missing, downdate):
    """The fast path against gpytorch's ExactMarginalLogLikelihood, also with beams missing
    from the training pings (NaN targets: gpytorch's observation_nan_policy("mask")): one
    factorisation per beam on its own pings, or for shared noise and a few missing pings one
    of all pings, downdated per beam (``fast.Downdated``)."""
    beams, v = toy(60)
    beams[np.random.default_rng(5).random(beams.shape) < missing] = np.nan
    cfg = MOGPRSensorConfig(cache_rank=0, noise=noise, trainer=TrainerConfig(iterations=1))
    est = MOGPRSensor(**vars(cfg)).fit(beams, v)
    assert torch.isnan(est.model.train_targets).any() == (missing > 0)
    assert fast.downdate_is_cheaper(est.model.train_targets) == downdate
    model = est.model.train()
    with torch.no_grad():
        g = torch.Generator().manual_seed(2)
        for p in model.parameters():
            if p.requires_grad:
                p.add_(0.3 * torch.randn(p.shape, generator=g, dtype=p.dtype))
    params = [p for p in model.parameters() if p.requires_grad]
    ref, nll = gp.gpytorch_loss(model), gp.fast_nll(model, list(est.cfg.kernels))
    assert float(nll.detach()) == pytest.approx(float(ref.detach()), rel=1e-9)
    for a, b in zip(torch.autograd.grad(ref, params), torch.autograd.grad(nll, params)):
        np.testing.assert_allclose(b.numpy(), a.numpy(), rtol=1e-6, atol=1e-9)


@pytest.fixture(scope="module")
def toy_sensor():
    """``trained()``: 300 random pings, 30 iterations, exact variance."""
    return trained()


@pytest.mark.parametrize("linear_mean", [pytest.param("per_beam", marks=pytest.mark.slow), "common"])
def test_recovers_a_known_bias_and_scale_factor_on_the_simulator(linear_mean, mission_sensor):
    """Per-beam biases and a common scale factor: the per-beam mean's own slopes find the scale
    factor; the common mean (eq. (eqn:7)) finds it with half their standard error and leaves
    the per-beam differences to the kernel (measured: mu_r RMSE 0.0008 vs 0.0013 per beam).
    The common-mean model is the session's ``mission_sensor``."""
    if linear_mean == "common":
        est = mission_sensor
    else:
        est = MOGPRSensor(linear_mean=linear_mean, cache_rank=0).fit(
            *missions(MISSIONS, (1.0, 2.5), duration=MISSION_S))
    test_beams, test_v = missions([7, 8], (1.0, 2.5), duration=MISSION_S)
    mu, _, jac = est.systematic_error(test_v)
    T = janus_matrix()
    truth = (SCALE * test_v) @ T.T + BIAS  # eq. (eqn:7) less T v
    assert np.sqrt(np.mean((mu - truth) ** 2)) < 1.5e-3  # m/s per beam, noise 0.02
    # the scale factor along x, where the missions' speeds vary (their v_z spans a few cm/s, so
    # the z column is not identifiable from them), within 3 standard errors of the GLS slope
    cache = est.cache
    slope = cache.mean_A[:, 0] * est.y_std / est.x_std[0]
    se = np.sqrt(cache.basis_Minv[:, 0, 0]) * est.y_std / est.x_std[0]
    assert (np.abs(slope - SCALE * T[:, 0]) < 3 * se).all() and (se < 2e-3).all(), (slope, SCALE * T[:, 0], se)
    if linear_mean == "per_beam":
        assert (np.abs(np.median(jac, axis=0)[:, 0] - slope) < se).all()  # the kernel adds little to it
    else:
        assert np.allclose(slope / T[:, 0], slope[0] / T[0, 0]) and (se < 1e-3).all()  # one s for all beams
        assert (np.abs(np.median(jac, axis=0)[:, 0] - SCALE * T[:, 0]) < 2e-3).all()
    v_hat, cov = est.predict(test_beams)
    err, ls_err = v_hat - test_v, least_squares(test_beams, T).velocity - test_v
    rmse = lambda e: np.sqrt(np.mean(np.sum(e**2, 1)))  # noqa: E731
    assert rmse(err) < 1.03 * rmse(oracle(test_beams) - test_v) and rmse(err) < 0.9 * rmse(ls_err)
    coverage = np.mean(np.abs(err) <= 2 * np.sqrt(np.diagonal(cov, axis1=1, axis2=2)), axis=0)
    assert ((coverage > 0.9) & (coverage < 0.99)).all(), coverage


@pytest.mark.slow
def test_unbiased_off_the_training_speeds():
    """Trained on slow missions (1.0-1.4 m/s), tested on fast ones (2.1-2.5 m/s) with a bias and a
    1% scale factor: the forward model extrapolates the scale factor, so its mean error is a
    small fraction of LS's and its RMSE that of the calibrated oracle; its covariance grows with
    the extrapolation (the GLS weights' uncertainty) and still covers the error. The x mean
    error's ratio to LS's depends on the noise realisation as much as on n (measured with Adam's
    50 steps: 0.11-0.37 over realisations at 2400 pings, 0.14-0.41 at 1200); here, at 1200 pings
    (missions 1-3), 0.31 with the converged fit (L-BFGS, the default) and 0.25 with Adam's 50
    steps, both keeping the RQ term; the bound, 0.4 x LS's, is the top of that spread."""
    beams, v = missions([1, 2, 3], (1.0, 1.4))
    test_beams, test_v = missions([9, 10], (2.1, 2.5))
    est = MOGPRSensor().fit(beams, v)
    v_hat, cov = est.predict(test_beams)
    T = janus_matrix()
    err, ls_err = v_hat - test_v, least_squares(test_beams, T).velocity - test_v
    assert (np.abs(err.mean(0)) < 0.4 * np.abs(ls_err.mean(0)).max()).all(), (err.mean(0), ls_err.mean(0))
    rmse = lambda e: np.sqrt(np.mean(np.sum(e**2, 1)))  # noqa: E731
    assert rmse(err) < 1.1 * rmse(oracle(test_beams) - test_v)
    in_range_cov = est.predict(beams[:200])[1]
    assert np.trace(cov, axis1=1, axis2=2).mean() > np.trace(in_range_cov, axis1=1, axis2=2).mean()
    coverage = np.mean(np.abs(err) <= 2 * np.sqrt(np.diagonal(cov, axis1=1, axis2=2)), axis=0)
    assert (coverage > 0.85).all(), coverage


def test_missing_beams_use_the_remaining_rows(toy_sensor):
    est = toy_sensor
    beams, v = toy(200, seed=9)
    full, cov_full = est.predict(beams)
    three = beams.copy()
    three[:, 2] = np.nan
    v3, cov3 = est.predict(three)
    rows = [0, 1, 3]
    rmse = lambda e: np.sqrt(np.mean(np.sum(e**2, 1)))  # noqa: E731
    assert np.isfinite(v3).all()
    assert rmse(v3 - v) < 1.1 * rmse(oracle(beams, rows) - v)  # a 3-beam answer, as good as calibrated LS's
    assert (np.trace(cov3, axis1=1, axis2=2) > np.trace(cov_full, axis1=1, axis2=2)).all()
    two = three.copy()
    two[:10, 0] = np.nan
    v2, cov2 = est.predict(two)
    assert np.isnan(v2[:10]).all() and np.isnan(cov2[:10]).all() and np.isfinite(v2[10:]).all()


def test_other_beam_pitch_and_save_load(tmp_path):
    T = janus_matrix(30.0)
    beams, v = toy(300)
    beams = v @ T.T + BIAS + 0.02 * np.random.default_rng(1).standard_normal(beams.shape)
    est = MOGPRSensor(beam_pitch_deg=30.0, trainer=TrainerConfig(iterations=20)).fit(beams, v)
    v_hat, cov = est.predict(beams)
    assert np.sqrt(np.mean((v_hat - v) ** 2)) < 1.1 * np.sqrt(np.mean(((beams - BIAS) @ np.linalg.pinv(T).T - v) ** 2))
    est.save(tmp_path / "sensor.pt")
    loaded = MOGPRSensor().load(tmp_path / "sensor.pt")
    assert loaded.cfg.beam_pitch_deg == 30.0
    v2, cov2 = loaded.predict(beams)
    np.testing.assert_allclose(v2, v_hat, rtol=1e-10)
    np.testing.assert_allclose(cov2, cov, rtol=1e-8)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="beams must be"):
        MOGPRSensor().fit(np.zeros((10, 3)), np.zeros((10, 3)))
    with pytest.raises(RuntimeError, match="before fit"):
        MOGPRSensor().predict(np.ones((2, 4)))


def test_beam_level_output_removes_the_systematic_error(toy_sensor):
    est = toy_sensor
    beams, v = toy(200, seed=11)
    beams[:20, :2] = np.nan  # two beams: no velocity of its own, the last one is held
    corrected, variance = est.predict_beams(beams)
    T = janus_matrix()
    truth = v @ T.T  # what the beams would read without the error model of eq. (eqn:7), less noise
    ok = np.isfinite(beams)
    np.testing.assert_array_equal(np.isfinite(corrected), ok)
    resid = (corrected - truth)[ok]
    assert abs(resid.mean()) < 2e-3 and np.std(resid) < 1.1 * 0.02
    assert (variance >= est.noise_variance()).all() and np.isfinite(variance).all()


def test_a_beam_dead_in_the_training_data_is_left_out(tmp_path):
    """Beam 3 never returns while training: the model learns the other three, each on the pings
    that have it, and matches calibrated LS on them; beam 3 at prediction is not used, since
    its error is unknown; save/load keeps which beams were learned."""
    beams, v = toy(300)
    beams[:, 2] = np.nan
    beams[::7, 0] = np.nan  # and some pings of beam 1 missing: beam 1 trains without them
    est = MOGPRSensor(cache_rank=0, trainer=TrainerConfig(iterations=30)).fit(beams, v)
    np.testing.assert_array_equal(est.trained, [True, True, False, True])
    Y = est.model.train_targets
    assert Y.shape == (300, 3) and torch.isnan(Y[:, 0]).sum() == len(range(0, 300, 7)) and torch.isfinite(Y[:, 1:]).all()
    test, v_test = toy(200, seed=9)
    v_hat, cov = est.predict(test)  # beam 3 received but not used
    np.testing.assert_allclose(v_hat, est.predict(np.where(np.arange(4) == 2, np.nan, test))[0], atol=1e-12)
    rmse = lambda e: np.sqrt(np.mean(np.sum(e**2, 1)))  # noqa: E731
    assert rmse(v_hat - v_test) < 1.1 * rmse(oracle(test, [0, 1, 3]) - v_test)
    corrected, variance = est.predict_beams(test)
    assert np.isnan(corrected[:, 2]).all() and np.isnan(variance[:, 2]).all() and np.isfinite(corrected[:, [0, 1, 3]]).all()
    est.save(tmp_path / "sensor.pt")
    loaded = MOGPRSensor().load(tmp_path / "sensor.pt")
    np.testing.assert_array_equal(loaded.trained, est.trained)
    np.testing.assert_allclose(loaded.predict(test)[0], v_hat, rtol=1e-10)


@pytest.mark.parametrize("rank", [0, 400])
def test_each_beam_is_the_gp_on_its_own_pings(rank):
    """With beams missing from training pings, output t's posterior is the GP of its observed
    rows alone (mean and latent variance against a direct solve), with the cached eigenpairs
    too (rank above the rows: exact); the basis mean then comes from those rows as well."""
    beams, v = toy(150, seed=4)
    beams[np.random.default_rng(6).random(beams.shape) < 0.25] = np.nan
    est = MOGPRSensor(cache_rank=rank, linear_mean="per_beam",
                                        trainer=TrainerConfig(iterations=10)).fit(beams, v)
    cache, spec = est.cache, est.cache.spec
    X, Y = est.model.train_inputs[0], est.model.train_targets
    Xs = torch.as_tensor(np.random.default_rng(3).normal(size=(10, 3)))
    H, Hs = (torch.cat([A, torch.ones(len(A), 1, dtype=A.dtype)], 1) for A in (X, Xs))
    m, var = cache.predict(Xs.numpy(), predictive=False)
    for t in range(4):
        ok = torch.isfinite(Y[:, t])
        S = cross_kernel(spec, X[ok], X[ok]) + float(cache.noise[t]) * torch.eye(int(ok.sum()), dtype=X.dtype)
        Ks = cross_kernel(spec, Xs, X[ok])
        SinvH = torch.linalg.solve(S, H[ok])
        beta = torch.linalg.solve(H[ok].T @ SinvH, SinvH.T @ Y[ok, t])  # GLS on the observed rows
        mean = Hs @ beta + Ks @ torch.linalg.solve(S, Y[ok, t] - H[ok] @ beta)
        rho = Hs - Ks @ SinvH
        v_ref = (torch.diagonal(cross_kernel(spec, Xs, Xs)) - (Ks * torch.linalg.solve(S, Ks.T).T).sum(1)
                 + (rho * torch.linalg.solve(H[ok].T @ SinvH, rho.T).T).sum(1))
        np.testing.assert_allclose(m[:, t], mean.numpy(), rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(var[:, t], v_ref.numpy(), rtol=1e-6, atol=1e-12)


@pytest.mark.slow
def test_training_on_each_beams_own_pings_beats_complete_pings_only():
    """A quarter of the beams missing at random: only 32% of the pings have all four, but the
    per-beam training set keeps 75% of every beam's; the learned error is then nearer the truth
    than a model trained on the complete pings alone (the same pings without their partial ones;
    measured: mu_r RMSE 0.0009 vs 0.0016 m/s)."""
    beams, v = missions([1, 2, 3], (1.0, 2.5), duration=300.0)
    beams[np.random.default_rng(8).random(beams.shape) < 0.25] = np.nan
    cfg = lambda: MOGPRSensorConfig(cache_rank=0, trainer=TrainerConfig(iterations=30))  # noqa: E731
    per_beam = MOGPRSensor(**vars(cfg())).fit(beams, v)
    complete = np.isfinite(beams).all(1)
    only_complete = MOGPRSensor(**vars(cfg())).fit(beams[complete], v[complete])
    test_v = missions([7, 8], (1.0, 2.5), duration=MISSION_S)[1]
    truth = (SCALE * test_v) @ janus_matrix().T + BIAS
    err = [np.sqrt(np.mean((m.systematic_error(test_v)[0] - truth) ** 2)) for m in (per_beam, only_complete)]
    assert per_beam.model.train_targets.shape[0] == np.isfinite(beams).any(1).sum() and err[0] < 0.8 * err[1], err


@pytest.mark.slow
def test_a_constant_beam_error_is_not_modelled_as_structure(constant_error_sensor):
    """Eq. (eqn:7) with one bias for all beams and scale 0 (the A-KIT sweep's case): the residual
    is a constant plus white noise, so BIC drops every kernel term and the scale factor, and the
    sensor is LS on the beams less the GLS bias, with the noise of the data. Without term
    selection the kernel keeps structure fitted to the beam noise: its error differs between the
    beams, which LS geometry turns into a horizontal velocity bias (measured: spread over the
    beams 0.00038 m/s per test ping on average with the converged fit, L-BFGS, the default, and
    0.0010 after Adam's 50 steps, against 0)."""
    beams, v = constant_error_missions()
    selected = constant_error_sensor  # term_selection=bic, the default
    kept_all = MOGPRSensor(cache_rank=0, term_selection="none").fit(beams, v)
    assert not selected.kept.any() and kept_all.kept.all() and selected.describe()["kernels_kept"] == []
    test_beams, test_v = missions([7, 8], (1.0, 2.5), duration=MISSION_S)
    mu, var, _ = selected.systematic_error(test_v)
    assert np.ptp(mu) < 1e-12 and np.ptp(kept_all.systematic_error(test_v)[0], axis=1).mean() > 2e-4
    T = janus_matrix()
    residual = beams - v @ T.T
    w = 1.0 / selected.noise_variance()  # the GLS bias is the noise-weighted mean residual, its variance 1 / sum w
    np.testing.assert_allclose(mu[0, 0], (residual * w).sum() / (w * len(residual)).sum(), rtol=1e-9)
    np.testing.assert_allclose(var, 1.0 / (w * len(residual)).sum(), rtol=1e-6)
    np.testing.assert_allclose(selected.noise_variance(), residual.var(0), rtol=0.03)  # fitted noise is noise again
    v_hat, cov = selected.predict(test_beams)  # weighted LS on the beams less the bias
    W = np.diag(1.0 / (selected.noise_variance() + var[0]))
    np.testing.assert_allclose(cov[0], np.linalg.inv(T.T @ W @ T), rtol=1e-9)
    np.testing.assert_allclose(v_hat, (test_beams - mu) @ (cov[0] @ T.T @ W).T, atol=1e-12)


def test_term_selection_keeps_structure_the_data_hold(mission_sensor):
    """Per-beam biases under the common mean are the kernel's to model (the other sensor
    tests): BIC keeps a term, and the learned error is as near the truth as without selection."""
    beams, v = missions(MISSIONS, (1.0, 2.5), duration=MISSION_S)
    cfg = lambda selection: MOGPRSensorConfig(cache_rank=0, term_selection=selection)  # noqa: E731
    selected, kept_all = mission_sensor, MOGPRSensor(**vars(cfg("none"))).fit(beams, v)
    assert selected.kept.any()
    test_v = missions([7, 8], (1.0, 2.5), duration=MISSION_S)[1]
    truth = (SCALE * test_v) @ janus_matrix().T + BIAS
    err = [np.sqrt(np.mean((m.systematic_error(test_v)[0] - truth) ** 2)) for m in (selected, kept_all)]
    assert err[0] < 1.1 * err[1] + 1e-4, err
    with pytest.raises(ValueError, match="estimator.term_selection"):
        MOGPRSensor(**vars(cfg("aic"))).fit(beams[:50], v[:50])


def test_posterior_without_kernel_terms_is_generalised_least_squares():
    """Every term dropped: the posterior is the linear mean alone, so (per beam, noise sigma^2)
    its mean is the OLS fit on that beam's rows and its variance h^T (H^T H / sigma^2)^-1 h."""
    est = trained(n=120, iterations=5, linear_mean="per_beam")
    X, Y = est.model.train_inputs[0], est.model.train_targets
    Y = Y.clone()
    Y[::7, 2] = float("nan")  # a beam missing on some pings: its own rows
    noise = torch.full((4,), 0.3, dtype=X.dtype)
    cache = PosteriorCache(X, Y, [], noise, torch.zeros(4, 3, dtype=X.dtype), torch.zeros(4, dtype=X.dtype),
                           rank=8, basis_mean=True)
    assert cache.X.shape[0] == 0  # nothing to compare a ping with: prediction costs O(1) in n
    Xs = np.random.default_rng(4).normal(size=(6, 3))
    mean, var = cache.predict(Xs, predictive=False)
    H, Hs = np.column_stack([X.numpy(), np.ones(len(X))]), np.column_stack([Xs, np.ones(len(Xs))])
    for j in range(4):
        ok = np.isfinite(Y[:, j].numpy())
        beta = np.linalg.lstsq(H[ok], Y[ok, j].numpy(), rcond=None)[0]
        np.testing.assert_allclose(mean[:, j], Hs @ beta, rtol=1e-9, atol=1e-12)
        cov = 0.3 * np.linalg.inv(H[ok].T @ H[ok])
        np.testing.assert_allclose(var[:, j], np.einsum("mp,pq,mq->m", Hs, cov, Hs), rtol=1e-9)
    _, _, jac = cache.predict_with_jacobian(Xs)
    np.testing.assert_allclose(jac, np.broadcast_to(cache.mean_A, jac.shape))


def test_supported_weights_is_the_bic_z_test():
    """Independent weights with known covariance: b_k = rhs_k / M_kk, z_k^2 = rhs_k^2 / M_kk, and a
    weight stays iff z_k^2 > log n. Correlated weights: the one left is tested again on its own."""
    n = 1000  # log n = 6.9
    M = torch.diag(torch.tensor([4.0, 9.0, 1.0], dtype=torch.float64))
    rhs = torch.tensor([6.0, 6.0, 2.0], dtype=torch.float64)  # z^2 = 9, 4, 4
    assert supported_weights(M, rhs, n).tolist() == [True, False, False]
    # two strongly correlated weights that each look weak beside the other, yet one is needed
    M = torch.tensor([[1.0, 0.99], [0.99, 1.0]], dtype=torch.float64) * 100.0
    rhs = torch.tensor([40.0, 40.0], dtype=torch.float64)
    assert supported_weights(M, rhs, n).sum() == 1
    assert supported_weights(M, rhs * 0.1, n).sum() == 0


@pytest.mark.slow
def test_a_noise_that_grows_with_speed_gets_an_r_that_follows_it():
    """Beam noise std 0.02 + 0.03 |v| over 0.5-2.5 m/s: ``noise_model=speed`` fits its profile
    (the std within 10% of the truth at 0.5, 1.5 and 2.5 m/s) and covers the error at 2 sigma
    in [0.90, 0.99] in each third of the speed range on every axis (measured 0.945-0.973), where
    the constant noise over-covers the slow third and under-covers the fast one (0.992-0.995,
    0.890-0.901)."""
    def speed_noise(n, rng):
        v = np.column_stack([rng.uniform(0.5, 2.5, n), rng.normal(0, 0.3, n), rng.normal(0, 0.05, n)])
        return simulate_beams(v, 0.011, 0.01, 0.02, rng, janus_matrix(), noise_speed_coeff=0.03), v

    beams, v = speed_noise(800, np.random.default_rng(0))
    test_beams, test_v = speed_noise(3000, np.random.default_rng(1))
    coverage = {}
    for model in ("constant", "speed"):
        est = MOGPRSensor(cache_rank=0, noise_model=model, trainer=TrainerConfig(iterations=30))
        est.fit(beams, v)
        v_hat, cov = est.predict(test_beams)
        coverage[model] = np.array([[c[a] for a in "xyz"] for c in coverage_by_speed(v_hat, test_v, cov).values()])
    speeds = np.array([[0.5, 0, 0], [1.5, 0, 0], [2.5, 0, 0]])
    std = np.sqrt(est.noise_variance()[0] * est.noise_factor(speeds))
    assert np.allclose(std, 0.02 + 0.03 * speeds[:, 0], rtol=0.1), std
    assert ((coverage["speed"] >= 0.90) & (coverage["speed"] <= 0.99)).all(), coverage["speed"]
    assert (coverage["constant"][0] > 0.99).all() and (coverage["constant"][2] < 0.905).all(), coverage["constant"]


def test_held_out_residuals_are_the_gp_conditioned_on_the_other_trajectories():
    """transfer.held_out_residuals (the leave-one-group-out formula, R&W sec. 5.4.2) against the
    posterior mean of the same GP (the kernel plus the broad linear-mean prior) conditioned on
    the other groups' pings only, solved directly; a beam not observed on a ping is NaN there."""
    est = trained(n=60, iterations=10, kernels=["rbf", "matern32"])
    X, Y = est.model.train_inputs[0], est.model.train_targets.clone()
    Y[5, 2] = float("nan")
    groups = np.repeat([1, 2, 3], 20)
    noise = np.array([0.3, 0.4, 0.5, 0.6])
    spec = gp.kernel_spec(est.model, ["rbf", "matern32"])
    got = transfer.held_out_residuals(X, Y, noise, spec, groups)
    H = torch.cat([X, torch.ones(len(X), 1, dtype=X.dtype)], 1)
    K = (cross_kernel(spec, X, X) + transfer.MEAN_PRIOR_VARIANCE * H @ H.T).numpy()
    for j in range(4):
        for g in (1, 2, 3):
            train = np.flatnonzero((groups != g) & np.isfinite(Y[:, j].numpy()))
            held = np.flatnonzero((groups == g) & np.isfinite(Y[:, j].numpy()))
            mean = K[np.ix_(held, train)] @ np.linalg.solve(K[np.ix_(train, train)] + noise[j] * np.eye(len(train)),
                                                            Y[train, j].numpy())
            np.testing.assert_allclose(got[held, j], Y[held, j].numpy() - mean, rtol=1e-7, atol=1e-9)
    assert np.isnan(got[5, 2]) and np.isfinite(got[5, [0, 1, 3]]).all()


def test_the_error_velocity_is_the_beam_noise_without_the_labels_error():
    """Labels with an error of their own (0.015 m/s per axis, the part GT labels add): the GP's
    sigma_n holds it, so R with noise_level=likelihood is too large; the error velocity holds the
    beams' own noise only (0.02 m/s), so R with noise_level=error_velocity is LS's honest R to
    within 10% (measured +4%: the estimate's error and the GP's own variance var_r; +56% with
    the likelihood's)."""
    beams, v = toy(600, seed=4)
    label = v + np.random.default_rng(5).normal(0.0, 0.015, v.shape)
    T = janus_matrix()
    honest = 0.02**2 * np.linalg.inv(T.T @ T)
    R = {}
    for level in ("likelihood", "error_velocity"):
        est = MOGPRSensor(cache_rank=0, kernels=["rbf"], noise_level=level,
                          trainer=TrainerConfig(iterations=30)).fit(beams, label)
        R[level] = est.predict(beams[:50])[1].mean(0)
    ratio = {k: np.diag(r)[:2] / np.diag(honest)[:2] for k, r in R.items()}
    assert (ratio["likelihood"] > 1.3).all(), ratio  # 0.02^2 + the label's 0.015^2 through T
    np.testing.assert_allclose(ratio["error_velocity"], 1.0, atol=0.1)
    with pytest.raises(ValueError, match="estimator.noise_level"):
        MOGPRSensor(noise_level="spectral")
