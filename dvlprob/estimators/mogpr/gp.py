"""The multitask GP that both MOGPR estimators train: standardised inputs X (n, d) to outputs
Y (n, t), B = I (eq. (Kronecker)), the configured sum of ARD kernels, a linear mean held fixed
during training, hyperparameters by the training loop's optimiser (L-BFGS to convergence by
default, from a start on a subset of the pings; or Adam's budget) on the exact NLL (fast path or
plain gpytorch) or on a sparse bound (``sparse.py``), and the precomputed posterior (eqs.
(mean_gpr), (cov_gpr)) for prediction.

The estimators own what their inputs and outputs mean; this module only fits and predicts.
"""

from __future__ import annotations

import math
from typing import Callable

import gpytorch
import torch

from dvlprob.config import GPConfig
from dvlprob.estimators.mogpr import sparse, svgp
from dvlprob.estimators.mogpr.cache import KernelSpec, Posterior, PosteriorCache, SharedBasis
from dvlprob.estimators.mogpr.fast import ExactNLL, Workspace
from dvlprob.estimators.mogpr.model import (LinearMean, MOGPRModel, data_kernel, flat_hyperparameters,
                                            kernel_hyperparameters, likelihood, noise_variances, scale_kernels)
from dvlprob.estimators.training import History, fit

DTYPE = torch.float64
#: Initial hyperparameters, in standardised units, as (lengthscale, outputscale / v) per kernel
#: and noise / v, where v is the mean variance of the residual targets (targets minus the mean
#: function). Chosen on A-KIT (trajectories 1-11, bias 0.011) so that 50 Adam steps (lr 0.1)
#: reach the loss of 300 steps; with gpytorch's defaults (noise 0.69) 50 steps leave the noise
#: near 0.7 and the model useless.
#: - ``near_linear`` (MOGPR, zero mean): the GP itself carries the near-linear beam-to-velocity
#:   map, which takes long lengthscales and large signal variance (RBF, RQ); Matern 3/2 starts
#:   as the short-range term (it is given the long-range role when it is the only kernel).
#: - ``residual`` (MOGPR with the LS mean, MOGPRSensor): what is left after a linear mean is
#:   local and small: unit lengthscales, mostly noise.
INIT = {
    "near_linear": {"long": (12.0, 4.0), "short": (1.0, 0.01), "noise": 0.02},
    "residual": {"long": (1.0, 0.1), "short": (1.0, 0.1), "noise": 0.5},
}
INIT_RQ_ALPHA = 1.0  # the paper's RQ exponent
#: ``inference=auto`` is exact up to this many training pings, sparse above: the paper's split
#: (4,400) stays exact; the fast exact path trains the paper's MOGPR at n = 4,400 in 270-300 s on
#: the 2-core machine, and its cost grows as n^3 (n = 5,000: ~7 min).
EXACT_MAX_N = 5000
#: ``inference=sparse`` is SGPR while its n x m cross-covariances fit, SVGP with minibatches
#: beyond: SGPR's autograd keeps ~12 n x m float64 tensors (measured process peak 5.1 GiB at
#: n = 50,000, m = 1,024: n m = 5.1e7, benchmarks/mogpr_scale.py), so n m <= 1.5e8 stays under
#: ~15 GiB of the 24 GiB machine.
SGPR_MAX_NM = 150_000_000
#: L-BFGS iterations of the noise refit after term selection: one or a few noise levels, a
#: smooth problem (the simulator's converges in 5 loss evaluations; 20 and 100 give the same noise).
NOISE_REFIT_ITERATIONS = 20


def inference_for(cfg: GPConfig, n: int) -> str:
    """The inference a model on n training pings uses: ``exact``, ``sgpr`` or ``svgp``
    (``estimator.inference``: ``auto`` picks by ``EXACT_MAX_N``, ``sparse`` by ``SGPR_MAX_NM``)."""
    choice = cfg.inference
    if choice == "auto":
        choice = "exact" if n <= EXACT_MAX_N else "sparse"
    if choice == "sparse":
        choice = "sgpr" if n * min(cfg.inducing, n) <= SGPR_MAX_NM else "svgp"
    return choice


def build_model(X: torch.Tensor, Y: torch.Tensor, mean: LinearMean, cfg: GPConfig, init: str,
                inference: str = "exact", inducing: torch.Tensor | None = None) -> MOGPRModel:
    """The gpytorch model on X (n, d), Y (n, t) with the initial hyperparameters ``INIT[init]``;
    a sparse ``inference`` adds inducing points (``inducing``, else k-means on X)."""
    kernel = data_kernel(list(cfg.kernels), cfg.ard, X.shape[1], cfg.max_lengthscale)
    if inference != "exact" and inducing is None:
        inducing = sparse.kmeans(X, cfg.inducing, cfg.trainer.seed)
    model = MOGPRModel(X, Y, likelihood(cfg.noise, Y.shape[1]), kernel, mean,
                       inducing if inference == "sgpr" else None).to(DTYPE)
    if inference == "svgp":  # the variational model shares the kernel, likelihood and mean
        model.svgp = svgp.SVGPModel(model, inducing)
    start = INIT[init]
    with torch.no_grad():
        v = float(nan_variance(Y - mean(X)).mean())
        for name, term in zip(cfg.kernels, scale_kernels(model.kernel)):
            short = name == "matern32" and len(cfg.kernels) > 1
            lengthscale, scale = start["short" if short else "long"]
            if cfg.max_lengthscale is not None:  # start inside a bounded range
                lengthscale = min(lengthscale, 0.5 * cfg.max_lengthscale)
            term.base_kernel.lengthscale = lengthscale
            term.outputscale = scale * v
            if name == "rq":
                term.base_kernel.alpha = INIT_RQ_ALPHA
        lik = model.likelihood
        if lik.has_task_noise:  # split between the per-output and the global noise
            lik.task_noises = torch.full((Y.shape[1],), start["noise"] * v / 2, dtype=DTYPE)
            lik.noise = start["noise"] * v / 2
        else:
            lik.noise = start["noise"] * v
    return model


def nan_variance(R: torch.Tensor) -> torch.Tensor:
    """The unbiased variance of each column of R (n, t) over its finite entries, ``(t,)``."""
    ok = torch.isfinite(R)
    count = ok.sum(0)
    R0 = torch.where(ok, R, 0.0)
    centred = torch.where(ok, R0 - R0.sum(0) / count, 0.0)
    return (centred ** 2).sum(0) / (count - 1)


def fast_nll(model: MOGPRModel, kernels: list[str], workspace: Workspace | None = None, every: int = 1
             ) -> torch.Tensor:
    """gpytorch's training loss ``-mll = NLL / (n t)`` through the fast exact path, on every
    ``every``-th training ping (1: all; the workspace is that many pings')."""
    X, Y = model.train_inputs[0][::every], model.train_targets[::every]
    R = Y - model.mean_module(X)
    ws = workspace if workspace is not None else Workspace(X.shape[0], X.dtype)
    return ExactNLL.apply(X, R, noise_variances(model.likelihood), not model.likelihood.has_task_noise,
                          tuple(kernels), ws, *flat_hyperparameters(model, kernels)) / Y.numel()


def gpytorch_loss(model: MOGPRModel) -> torch.Tensor:
    """The reference loss: plain gpytorch, exact (Cholesky at any size), NaN targets masked."""
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
    with gpytorch.settings.max_cholesky_size(10**7), gpytorch.settings.observation_nan_policy("mask"):
        return -mll(model(*model.train_inputs), model.train_targets)


#: What a warm start takes of a trained model's state: its kernel and noise hyperparameters (the
#: mean is made from the new data's standardisation).
WARM_PARTS = ("covar_module.", "likelihood.")


def converges(cfg: GPConfig) -> bool:
    """Whether the fit runs to a convergence criterion (L-BFGS), so that a warm start only saves time."""
    return cfg.trainer.optimizer == "lbfgs"


def warm_start(model: MOGPRModel, state: dict) -> None:
    """Set the kernel and noise hyperparameters of ``model`` to a saved model's (``model_state``)
    where their shapes agree."""
    own = model.state_dict()
    taken = {k: v for k, v in state["model"].items() if k.startswith(WARM_PARTS) and k in own and own[k].shape == v.shape}
    model.load_state_dict(taken, strict=False)


#: The jitter a fit that cannot go on resumes with: the noise variance floor (standardised
#: targets), gpytorch's ``psd_safe_cholesky``'s last float64 jitter (1e-8, times 10 on each of its
#: 3 tries).
JITTER_NOISE = 1e-6


def add_jitter(model: MOGPRModel) -> None:
    """Raise every noise variance of ``model``'s likelihood to at least ``JITTER_NOISE`` (jitter on
    the diagonal of K + sigma^2 I): ``training.fit``'s ``jitter``."""
    lik = model.likelihood
    with torch.no_grad():
        if lik.has_global_noise:
            lik.noise = torch.clamp(lik.noise, min=JITTER_NOISE)
        if lik.has_task_noise:
            lik.task_noises = torch.clamp(lik.task_noises, min=JITTER_NOISE)


def train(model: MOGPRModel, cfg: GPConfig, inference: str = "exact", progress: bool = False,
          desc: str = "gp", warm: tuple[dict, str] | None = None) -> History:
    """The configured optimiser on the exact NLL with the configured engine, or on the sparse
    bound of ``inference``, from the hyperparameters of ``warm`` (a saved state and its name; an
    exact model from an exact one only), else from a fit on a subset (``subset_start``) or the
    model's own; the n x n (n x m) buffers are freed after."""
    every, first = 0, None
    if warm is not None and inference == "exact" and warm[0].get("inference") == "exact":
        warm_start(model, warm[0])
    else:
        warm, every = None, start_every(model, cfg, inference)
        first = subset_start(model, cfg, every) if every else None
    history = train_from_here(model, cfg, inference, progress, desc)
    history.warm_start = None if warm is None else warm[1]
    if first is not None:
        history.start = {"every": every, "factorisations": first.evaluations, "loss": first.record()["loss"],
                         "converged": first.converged, "seconds": first.seconds, "rejected": first.rejected,
                         "fallback": first.fallback or None}
        history.seconds += first.seconds
    return history


def start_every(model: MOGPRModel, cfg: GPConfig, inference: str) -> int:
    """k of a cold fit's ``subset_start``, n // ``estimator.start_pings``, when it applies (exact
    inference, fast engine, L-BFGS, k >= 2); else 0."""
    k = len(model.train_targets) // cfg.start_pings if cfg.start_pings else 0
    return k if k >= 2 and inference == "exact" and cfg.engine == "fast" and converges(cfg) else 0


def subset_start(model: MOGPRModel, cfg: GPConfig, every: int) -> History:
    """A cold L-BFGS fit's start: the same L-BFGS from the documented init to its criterion on
    every ``every``-th training ping, a factorisation of n / k pings at about 1 / k^2 the cost of
    all n (the kernel's n^2 d terms dominate it there, benchmarks/mogpr_train.py). The loss is per
    target (NLL / (n t)), so the hyperparameters it ends at are those of the same data seen less
    densely, and the fit on all n goes on from there."""
    ws = Workspace(len(model.train_targets[::every]), DTYPE)
    return fit(model, lambda _: fast_nll(model, list(cfg.kernels), ws, every=every), cfg.trainer,
               jitter=lambda: add_jitter(model))


def train_from_here(model: MOGPRModel, cfg: GPConfig, inference: str, progress: bool, desc: str) -> History:
    """``train``'s fit from the model's current hyperparameters."""
    if inference == "svgp":
        return svgp.train_svgp(model.svgp, model.train_inputs[0], model.train_targets, cfg.trainer, progress, desc)
    if inference == "sgpr":
        ws = Workspace(model.train_inputs[0].shape[0], DTYPE, cols=model.inducing_points.shape[0])
        loss = lambda _: sparse.sgpr_loss(model, list(cfg.kernels), ws)  # noqa: E731
    elif cfg.engine == "fast":
        ws = Workspace(model.train_inputs[0].shape[0], DTYPE)
        loss = lambda _: fast_nll(model, list(cfg.kernels), ws)  # noqa: E731
    else:  # gpytorch
        loss = lambda _: gpytorch_loss(model)  # noqa: E731
    return fit(model, loss, cfg.trainer, progress=progress, desc=desc, jitter=lambda: add_jitter(model))


def kernel_spec(model: MOGPRModel, kernels: list[str], kept: list[bool] | None = None) -> KernelSpec:
    """The trained kernel terms as plain values, for the posterior cache; ``kept`` leaves out
    the terms ``select_terms`` dropped."""
    with torch.no_grad():
        spec = [(k, ls.detach(), float(s), None if a is None else float(a))
                for k, ls, s, a in kernel_hyperparameters(model, kernels)]
    return spec if kept is None else [term for term, keep in zip(spec, kept) if keep]


#: The inference whose models ``select_terms`` can prune: it needs the exact NLL or SGPR's
#: collapsed bound; SVGP's bound depends on its variational parameters, so it keeps every term.
SELECTABLE = ("exact", "sgpr")


def select_terms(model: MOGPRModel, kernels: list[str], inference: str = "exact") -> list[bool]:
    """Backward elimination of kernel terms by the Bayesian information criterion (Schwarz 1978;
    the criterion of GP kernel-structure search, Duvenaud et al. 2013): a term stays only if
    leaving it out raises the NLL by more than ``(k / 2) log N``, k its hyperparameters and
    N the observed targets. The weakest term (smallest rise) goes first, then the rest are
    tested again. The rise is measured with the other hyperparameters and the noise held at
    their trained values: refitting them could only lower it, so a term dropped here is one
    BIC would drop after refitting too. When a term is dropped the noise is refitted (with the
    kept terms held): the trained noise is low by what the dropped terms had fitted of it.
    Returns the kept mask, in the order of ``kernels``.

    The NLL is the exact one (``inference="exact"``) or, for SGPR, the negative collapsed
    bound on the trained inducing points (``sparse.spec_nll``): exact once no term is left and
    above the NLL while terms remain, so dropping the last term rises by the exact rise less the
    bound's gap, and a sparse model lets its last term go at least as readily as an exact one.

    Without it, a GP trained on a systematic error that is a constant (eq. (eqn:7) with scale
    0) keeps ~1e-3 m/s of structure fitted to the beam noise at short lengthscales: the NLL
    is flat there (it moves by < 1 nat, A-KIT 1-11), so 50 Adam steps stop anywhere on it."""
    if inference not in SELECTABLE:
        raise ValueError(f"select_terms needs inference in {SELECTABLE}, got {inference!r}")
    X, Y = model.train_inputs[0], model.train_targets
    with torch.no_grad():
        R = Y - model.mean_module(X)
        noise = noise_variances(model.likelihood)
        nll = exact_nll_of(model, kernels, R) if inference == "exact" else sgpr_nll_of(model, kernels, R)
        log_n = math.log(int(torch.isfinite(Y).sum()))
        kept = [True] * len(kernels)
        while any(kept):
            full = float(nll(kept, noise))
            rises = {i: float(nll([k and j != i for j, k in enumerate(kept)], noise)) - full
                     for i, k in enumerate(kept) if k}
            weakest = min(rises, key=rises.get)
            free = sum(h.numel() for h in flat_hyperparameters(model, kernels, [i == weakest for i in range(len(kernels))]))
            if rises[weakest] > 0.5 * free * log_n:
                break
            kept[weakest] = False
    if not all(kept):
        lik = model.likelihood
        opt = torch.optim.LBFGS(list(lik.parameters()), max_iter=NOISE_REFIT_ITERATIONS, line_search_fn="strong_wolfe")

        def closure() -> torch.Tensor:
            opt.zero_grad()
            loss = nll(kept, noise_variances(lik)) / Y.numel()
            loss.backward()
            return loss

        opt.step(closure)
    return kept


def exact_nll_of(model: MOGPRModel, kernels: list[str], R: torch.Tensor
                 ) -> Callable[[list[bool], torch.Tensor], torch.Tensor]:
    """The exact NLL (``fast.ExactNLL``) of residuals R (n, t) under the model's kernel terms
    flagged in ``keep``, at their trained values, as ``nll(keep, noise)``."""
    X, shared = model.train_inputs[0], not model.likelihood.has_task_noise
    ws = Workspace(X.shape[0], X.dtype)

    def nll(keep: list[bool], noise: torch.Tensor) -> torch.Tensor:
        kinds = tuple(name for name, k in zip(kernels, keep) if k)
        hyper = [h.detach() for h in flat_hyperparameters(model, kernels, keep)]
        return ExactNLL.apply(X, R, noise, shared, kinds, ws, *hyper)

    return nll


def sgpr_nll_of(model: MOGPRModel, kernels: list[str], R: torch.Tensor
                ) -> Callable[[list[bool], torch.Tensor], torch.Tensor]:
    """The negative SGPR collapsed bound (``sparse.spec_nll``) of residuals R (n, t) on the
    model's inducing points under the kernel terms flagged in ``keep``, as ``nll(keep, noise)``;
    each set's kernel matrices are computed once."""
    X, Z, shared = model.train_inputs[0], model.inducing_points.detach(), not model.likelihood.has_task_noise
    of_set: dict[tuple[bool, ...], Callable] = {}

    def nll(keep: list[bool], noise: torch.Tensor) -> torch.Tensor:
        if tuple(keep) not in of_set:
            with torch.no_grad():
                of_set[tuple(keep)] = sparse.spec_nll(X, R, Z, kernel_spec(model, kernels, keep))
        return of_set[tuple(keep)](noise, shared)

    return nll


def posterior(model: MOGPRModel, cfg: GPConfig, inference: str = "exact", basis_mean: bool = False,
              shared: SharedBasis | None = None, kept: list[bool] | None = None, select_mean: bool = False
              ) -> Posterior:
    """The prediction cache of a trained model (exact: rank ``cfg.cache_rank``; sparse: on its
    inducing points). ``basis_mean``: the linear mean is re-estimated by generalised least
    squares under the trained (approximate) kernel and written back into ``model.mean_module``;
    SVGP keeps its initial mean (at the sizes it is for, the GLS weights' standard error,
    ~sigma_n / sqrt(n), is negligible) and has no basis term in its variance. ``shared``: the
    GLS weights are common to the outputs (``cache.gls_linear_mean``). ``kept``: the kernel
    terms of ``select_terms`` (default all); ``select_mean``: exact and SGPR inference keep only
    the shared GLS weights the data support (``cache.supported_weights``)."""
    X, Y = model.train_inputs[0], model.train_targets
    mean = model.mean_module
    with torch.no_grad():
        spec, noise = kernel_spec(model, list(cfg.kernels), kept), noise_variances(model.likelihood).detach().clone()
        if inference == "exact":
            cache = PosteriorCache(X, Y, spec, noise, mean.A, mean.c, cfg.cache_rank, seed=cfg.trainer.seed,
                                   basis_mean=basis_mean, shared=shared, select_mean=select_mean)
        elif inference == "sgpr":
            cache = sparse.SparsePosterior.sgpr(X, Y, model.inducing_points.detach().clone(), spec, noise,
                                                mean.A, mean.c, basis_mean=basis_mean, shared=shared,
                                                select_mean=select_mean)
        elif inference == "svgp":
            cache = sparse.SparsePosterior.svgp(model.svgp, spec, noise, mean.A, mean.c)
        else:
            raise ValueError(f"no posterior for inference {inference!r}")
        mean.A.copy_(torch.as_tensor(cache.mean_A))
        mean.c.copy_(torch.as_tensor(cache.mean_c))
    return cache


def model_state(model: MOGPRModel, cfg: GPConfig, prediction_settings: tuple[str, ...], inference: str,
                training: dict | None = None) -> dict:
    """What a trained model is: its trained config fields, the inference it was trained with,
    training data and gpytorch state (with the inducing points of a sparse model), and the record
    of its fit (``History.record``) when there is one."""
    trained = {k: v for k, v in vars(cfg).items() if k != "trainer" and k not in prediction_settings}
    return {"config": {k: (list(v) if k == "kernels" else v) for k, v in trained.items()}, "inference": inference,
            "X": model.train_inputs[0], "Y": model.train_targets, "model": model.state_dict(),
            **({"training": training} if training is not None else {})}


def describe(model: MOGPRModel, inference: str) -> dict:
    """The inference a trained model used, its training size and its number of inducing points."""
    inducing = inducing_points_of(model, inference)
    return {"inference": inference, "n_train": int(model.train_inputs[0].shape[0]),
            "inducing": None if inducing is None else int(inducing.shape[0])}


def inducing_points_of(model: MOGPRModel, inference: str) -> torch.Tensor | None:
    """The inducing points of a sparse model (None for an exact one)."""
    if inference == "sgpr":
        return model.inducing_points
    return model.svgp.base_strategy.inducing_points if inference == "svgp" else None


#: Where a saved model keeps its inducing points, per sparse inference.
INDUCING_KEYS = {"sgpr": "inducing_points", "svgp": "svgp.variational_strategy.base_variational_strategy.inducing_points"}


def saved_inducing(state: dict) -> torch.Tensor | None:
    """The inducing points of a model saved by ``model_state`` (None for an exact model)."""
    key = INDUCING_KEYS.get(state["inference"])
    return None if key is None else state["model"][key]


def restore_config(cfg: GPConfig, state: dict) -> None:
    """Set the trained config fields saved by ``model_state``."""
    for key, value in state["config"].items():
        setattr(cfg, key, value)
