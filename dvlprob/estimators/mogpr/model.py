"""The gpytorch MOGPR: ``C(X, X) = B kron c(X, X)`` with B = I fixed (eq. (Kronecker)) over
the sum of ARD kernels ScaleKernel(RBF) + ScaleKernel(Matern 3/2) + ScaleKernel(RQ).

Shapes: n training pings, d inputs, t outputs (MOGPR: 4 beams -> 3 velocity axes; MOGPRSensor:
3 velocity axes -> 4 beam residuals). Inputs and outputs are standardised by the estimator
before they reach this module.
"""

from __future__ import annotations

import gpytorch
import torch

from dvlprob.config.estimator import GP_KERNELS

#: Kernels by config name (``GP_KERNELS``); the paper's equations for the three ARD kernels.
KERNELS = dict(zip(GP_KERNELS, (lambda **kw: gpytorch.kernels.RBFKernel(**kw),
                                lambda **kw: gpytorch.kernels.MaternKernel(nu=1.5, **kw),
                                lambda **kw: gpytorch.kernels.RQKernel(**kw))))
#: Lower end of a bounded lengthscale (standardised units).
MIN_LENGTHSCALE = 1e-3


class LinearMean(gpytorch.means.Mean):
    """A linear mean ``m(x) = x A^T + c`` (t outputs), held fixed while the kernel is trained.
    MOGPR: with A and c from LS this is the LS solution in standardised units, so away from
    the data the GP falls back to LS. MOGPRSensor: A and c are estimated from the data
    (``PosteriorCache(basis_mean=True)``)."""

    def __init__(self, A: torch.Tensor, c: torch.Tensor):
        super().__init__()
        self.register_buffer("A", A)
        self.register_buffer("c", c)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x @ self.A.T + self.c


def data_kernel(kernels: list[str], ard: bool, input_dims: int, max_lengthscale: float | None = None) -> gpytorch.kernels.Kernel:
    """Sum of ScaleKernel(k) over the named kernels (a non-empty subset of ``KERNELS``);
    ``max_lengthscale`` bounds every lengthscale (gpytorch Interval constraint)."""
    kw = {"ard_num_dims": input_dims if ard else None}
    if max_lengthscale is not None:
        kw["lengthscale_constraint"] = gpytorch.constraints.Interval(MIN_LENGTHSCALE, max_lengthscale)
    parts = [gpytorch.kernels.ScaleKernel(KERNELS[k](**kw)) for k in kernels]
    total = parts[0]
    for p in parts[1:]:
        total = total + p
    return total


def scale_kernels(kernel: gpytorch.kernels.Kernel) -> list[gpytorch.kernels.ScaleKernel]:
    """The ScaleKernel terms of a kernel built by ``data_kernel``, in order."""
    return list(kernel.kernels) if isinstance(kernel, gpytorch.kernels.AdditiveKernel) else [kernel]


def likelihood(noise: str, num_tasks: int) -> gpytorch.likelihoods.MultitaskGaussianLikelihood:
    """``shared``: one sigma_n for all outputs (the paper's parameter vector); ``per_task``:
    gpytorch's default, a noise per output plus a global one."""
    return gpytorch.likelihoods.MultitaskGaussianLikelihood(num_tasks, has_task_noise=noise == "per_task")


def noise_variances(lik: gpytorch.likelihoods.MultitaskGaussianLikelihood) -> torch.Tensor:
    """Total noise variance per output, (t,): ``sigma_n^2`` or ``task_noise_t + sigma_n^2``."""
    t = lik.num_tasks
    total = lik.noise.expand(t) if lik.has_global_noise else torch.zeros(t, dtype=lik.raw_task_noises.dtype)
    return total + lik.task_noises if lik.has_task_noise else total


def kernel_hyperparameters(model: MOGPRModel, kernels: list[str]) -> list[tuple[str, torch.Tensor, torch.Tensor, torch.Tensor | None]]:
    """(kind, lengthscale (1, d), outputscale, alpha or None) per kernel term, differentiable."""
    out = []
    for name, term in zip(kernels, scale_kernels(model.kernel)):
        base = term.base_kernel
        out.append((name, base.lengthscale, term.outputscale, base.alpha if name == "rq" else None))
    return out


def flat_hyperparameters(model: MOGPRModel, kernels: list[str], keep: list[bool] | None = None) -> list[torch.Tensor]:
    """lengthscale, outputscale[, alpha] per kernel term, in the order ``fast.ExactNLL`` and
    ``fast.CrossKernel`` take them; ``keep`` (one flag per term) leaves terms out."""
    hyper: list[torch.Tensor] = []
    for i, (kind, ls, s, alpha) in enumerate(kernel_hyperparameters(model, kernels)):
        if keep is None or keep[i]:
            hyper += [ls, s] + ([alpha] if kind == "rq" else [])
    return hyper


class MOGPRModel(gpytorch.models.ExactGP):
    """Exact multitask GP with the task covariance (IndexKernel) fixed to the identity, eq.
    (Kronecker) with B = I; t = ``train_y.shape[-1]``.

    ``forward(x (m, d)) -> MultitaskMultivariateNormal`` of shape (m, t). ``inducing_points``
    (m, d), trained with the hyperparameters, make it a sparse model (``sparse.py``); the exact
    ``forward`` stays the reference.
    """

    def __init__(self, train_x: torch.Tensor, train_y: torch.Tensor, lik: gpytorch.likelihoods.Likelihood,
                 kernel: gpytorch.kernels.Kernel, mean: gpytorch.means.Mean, inducing_points: torch.Tensor | None = None):
        super().__init__(train_x, train_y, lik)
        if inducing_points is not None:
            self.inducing_points = torch.nn.Parameter(inducing_points.clone())
        t = train_y.shape[-1]
        self.mean_module = mean
        self.covar_module = gpytorch.kernels.MultitaskKernel(kernel, num_tasks=t, rank=1)
        task = self.covar_module.task_covar_module
        task.covar_factor.data.zero_()  # B = 0 0^T + diag(1) = I, not trained
        task.var = torch.ones(t, dtype=train_x.dtype)
        task.covar_factor.requires_grad_(False)
        task.raw_var.requires_grad_(False)

    @property
    def kernel(self) -> gpytorch.kernels.Kernel:
        return self.covar_module.data_covar_module

    def forward(self, x: torch.Tensor) -> gpytorch.distributions.MultitaskMultivariateNormal:
        return gpytorch.distributions.MultitaskMultivariateNormal(self.mean_module(x), self.covar_module(x))
