"""Sparse inference for the multitask GP: m inducing points Z (m, d) instead of the n training
inputs, for training sets the exact O(n^3) path cannot take.

The model is the one of ``model.py`` (B = I, eq. (Kronecker); the same summed ARD kernels, noise
model and linear mean); only the approximation of the kernel matrix changes:

    K ~ Q = K_nm K_mm^-1 K_mn

**SGPR** (Titsias 2009, eq. 9), the collapsed bound, when the n x m cross-covariances fit in
memory. Per output t with noise sigma_t^2, on the residual r_t = y_t - m(X):

    F_t = log N(r_t | 0, Q + sigma_t^2 I) - tr(K - Q) / (2 sigma_t^2)

With L L^T = K_mm, P = L^-1 K_mn (m, n) and B_t = I + P P^T / sigma_t^2, Q is shared by all
outputs, so one O(n m^2) product P P^T serves every t; the rest is m x m.

Prediction (the SGPR posterior, as gpytorch's SGPRPredictionStrategy with the diagonal
correction) with Sigma_t = (K_mm + K_mn K_nm / sigma_t^2)^-1 = L^-T B_t^-1 L^-1:

    mean_t(x*) = m_t(x*) + k*^T a_t,        a_t = Sigma_t K_mn r_t / sigma_t^2
    var_t(x*)  = k** - k*^T W_t k*,         W_t = K_mm^-1 - Sigma_t

where k* = k(Z, x*) (m,). With the eigendecomposition P P^T = U diag(lam) U^T, shared by all
outputs, ``W_t = G diag(lam / (lam + sigma_t^2)) G^T`` with G = L^-T U (m, m): a ping costs
O(m) kernel evaluations and one m x m product for every output, instead of the n-sized ones of
the exact cache. With Z = X this is the exact GP.

SVGP (beyond memory) is in ``svgp.py``; both end in the same ``SparsePosterior``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

import numpy as np
import torch
from linear_operator.utils.cholesky import psd_safe_cholesky

from dvlprob.estimators.mogpr.cache import KernelSpec, Posterior, SharedBasis, basis, cross_kernel, gls_linear_mean, numpy
from dvlprob.estimators.mogpr.fast import CrossKernel, Workspace
from dvlprob.estimators.mogpr.model import MOGPRModel, flat_hyperparameters, noise_variances

if TYPE_CHECKING:
    from dvlprob.estimators.mogpr.svgp import SVGPModel

LOG_2PI = math.log(2.0 * math.pi)
#: Lloyd iterations of the k-means initialisation: the inducing points are optimised with the
#: hyperparameters afterwards, so the initialisation only has to spread them over the data.
KMEANS_ITERATIONS = 20
#: Rows of X per distance block in k-means (bounds its memory to ``KMEANS_BLOCK x m`` floats).
KMEANS_BLOCK = 8192


def kmeans(X: torch.Tensor, m: int, seed: int, iterations: int = KMEANS_ITERATIONS) -> torch.Tensor:
    """Inducing points: Lloyd's k-means on the rows of X (n, d) from a seeded k-means++ start
    (Arthur & Vassilvitskii 2007: each new centre drawn with probability proportional to its
    squared distance from the nearest one), ``-> (min(m, n), d)``; with m >= n, X itself.
    Empty clusters keep their centre."""
    n = X.shape[0]
    if m >= n:
        return X.clone()
    g = torch.Generator().manual_seed(seed)
    Z = torch.empty(m, X.shape[1], dtype=X.dtype)
    Z[0] = X[torch.randint(n, (1,), generator=g)]
    d2 = (X - Z[0]).square().sum(1)
    for k in range(1, m):
        cdf = d2.cumsum(0)  # inverse-CDF draw (torch.multinomial is ~100x slower at this n)
        Z[k] = X[torch.searchsorted(cdf, torch.rand(1, generator=g, dtype=X.dtype) * cdf[-1]).clamp_max(n - 1)]
        torch.minimum(d2, (X - Z[k]).square().sum(1), out=d2)
    for _ in range(iterations):
        z2 = (Z * Z).sum(1)  # nearest centre: argmin_j |z_j|^2 - 2 x . z_j
        labels = torch.cat([torch.addmm(z2, block, Z.T, alpha=-2.0).argmin(1) for block in X.split(KMEANS_BLOCK)])
        counts = torch.bincount(labels, minlength=m)
        sums = torch.zeros_like(Z).index_add_(0, labels, X)
        filled = counts > 0
        Z[filled] = sums[filled] / counts[filled, None].to(X.dtype)
    return Z


def sgpr_loss(model: MOGPRModel, kernels: list[str], workspace: Workspace | None = None) -> torch.Tensor:
    """``-sum_t F_t / (n t)``, the collapsed SGPR bound (module docstring) on the model's training
    data and ``model.inducing_points``, normalised like gpytorch's ``-mll`` of the exact model
    (an upper bound on it). K_nm goes through ``fast.CrossKernel`` (``workspace``: its (n, m)
    buffers, reused across iterations), K_mm and diag K through the gpytorch kernel."""
    X, Y = model.train_inputs[0], model.train_targets
    R = Y - model.mean_module(X)  # (n, t)
    kernel, Z = model.kernel, model.inducing_points
    L = psd_safe_cholesky(kernel(Z, Z).to_dense())
    ws = workspace if workspace is not None else Workspace(len(X), X.dtype, cols=len(Z))
    Kmn = CrossKernel.apply(X, Z, tuple(kernels), ws, *flat_hyperparameters(model, kernels)).T  # (m, n)
    # P P^T = L^-1 (K_mn K_nm) L^-T and P R = L^-1 (K_mn R): the n-sized work is two products
    # (half the flops, forward and backward, of solving for P itself)
    PP = torch.linalg.solve_triangular(L, torch.linalg.solve_triangular(L, Kmn @ Kmn.T, upper=False).T, upper=False)
    PR = torch.linalg.solve_triangular(L, Kmn @ R, upper=False)  # (m, t)
    nll = collapsed_nll(R, PP, PR, kernel(X, diag=True).sum(), noise_variances(model.likelihood),
                        not model.likelihood.has_task_noise)
    return nll / R.numel()


def collapsed_nll(R: torch.Tensor, PP: torch.Tensor, PR: torch.Tensor, trace_K: torch.Tensor | float,
                  noise: torch.Tensor, shared: bool) -> torch.Tensor:
    """``-sum_t F_t`` for residuals R (n, t) from ``P P^T`` (m, m) and ``P R`` (m, t), with
    ``P = L^-1 K_mn`` and ``L L^T = K_mm``, ``tr K = sum_i k(x_i, x_i)`` and the noise variances
    (t,) (``shared``: one value expanded): the collapsed bound of the module docstring. With no
    inducing points (m = 0, tr K = 0: no kernel terms) it is the exact NLL of white noise,
    ``1/2 sum (r^2 / sigma^2 + log 2 pi sigma^2)``; with Z = X, the exact NLL of the GP."""
    n, t = R.shape
    # one factorisation per noise level: a shared noise (t,) is one value expanded
    levels = noise[:1] if shared else noise
    weight = t // len(levels)  # outputs per level
    LB = torch.linalg.cholesky(torch.eye(len(PP), dtype=R.dtype) + PP / levels[:, None, None])  # (levels, m, m)
    rhs = (PR / levels[None, :]).T.reshape(len(levels), weight, len(PP)).transpose(1, 2)  # (levels, m, weight)
    c = torch.linalg.solve_triangular(LB, rhs, upper=False)
    logdet = weight * 2.0 * LB.diagonal(dim1=-2, dim2=-1).log().sum() + n * noise.log().sum()
    quad = ((R * R).sum(0) / noise).sum() - c.square().sum()
    trace = ((trace_K - PP.diagonal().sum()) / noise).sum()
    return 0.5 * (n * t * LOG_2PI + logdet + quad + trace)


def spec_nll(X: torch.Tensor, R: torch.Tensor, Z: torch.Tensor, spec: KernelSpec
             ) -> Callable[[torch.Tensor, bool], torch.Tensor]:
    """``collapsed_nll`` of the kernel terms in ``spec`` (plain values, ``gp.kernel_spec``) on
    inducing points Z, as a function of the noise variances (t,) and ``shared``: the kernel
    matrices are computed once, for ``gp.select_terms``. P is solved for and ``P P^T`` formed
    as a Gram matrix, positive semi-definite whatever the conditioning of a subset's K_mm (the
    two-product form of ``sgpr_loss`` is not: on a subset of the trained terms it made
    ``I + P P^T / sigma^2`` indefinite, ``benchmarks/mogpr_scale.py`` at n = 20,000). Every
    kernel here is stationary with ``k(x, x) = s``, so ``tr K = n sum_k s_k``. An empty spec
    keeps no inducing point, as ``SparsePosterior.sgpr`` does."""
    Z = Z if spec else Z[:0]
    L = psd_safe_cholesky(cross_kernel(spec, Z, Z))
    P = torch.linalg.solve_triangular(L, cross_kernel(spec, Z, X), upper=False)  # (m, n)
    PP, PR, trace_K = P @ P.T, P @ R, len(X) * sum(s for _, _, s, _ in spec)
    return lambda noise, shared: collapsed_nll(R, PP, PR, trace_K, noise, shared)


class SparsePosterior(Posterior):
    """The posterior of a sparse model on its inducing points Z (m, d): mean weights a (m, t)
    and ``W_t = G_t diag(w_t) G_t^T`` with w (q, t) and G (m, q) shared by the outputs (SGPR)
    or (t, m, q) per output (SVGP), so ``var = k** - sum_j (k*^T g_tj)^2 w_jt``."""

    def __init__(self, Z: torch.Tensor, spec: KernelSpec, noise: torch.Tensor, mean_A: torch.Tensor,
                 mean_c: torch.Tensor, a: torch.Tensor, G: torch.Tensor, w: torch.Tensor,
                 basis_SinvH: torch.Tensor | None = None, basis_Minv: torch.Tensor | None = None):
        super().__init__(Z, spec, noise, mean_A, mean_c, a, basis_SinvH, basis_Minv)
        self.G, self.w = numpy(G), numpy(w)

    def reduction(self, Ks: np.ndarray) -> np.ndarray:
        if self.G.ndim == 2:
            return (Ks @ self.G) ** 2 @ self.w
        return (((Ks @ self.G) ** 2) * self.w.T[:, None, :]).sum(-1).T  # (t, m*, q) -> (m*, t)

    @classmethod
    def sgpr(cls, X: torch.Tensor, Y: torch.Tensor, Z: torch.Tensor, spec: KernelSpec, noise: torch.Tensor,
             mean_A: torch.Tensor, mean_c: torch.Tensor, basis_mean: bool = False,
             shared: SharedBasis | None = None, select_mean: bool = False) -> "SparsePosterior":
        """The SGPR posterior of training data X (n, d), Y (n, t). ``basis_mean`` re-estimates the
        linear mean by generalised least squares under ``Q + sigma_t^2 I`` and adds its
        uncertainty to the variance, as ``PosteriorCache(basis_mean=True)`` does under K, with
        the cross-covariance k(X, x*) replaced by its Nystrom approximation ``P^T L^-1 k*``;
        ``select_mean`` keeps only the shared weights the data support. An empty spec (every
        term dropped) keeps no inducing point: the linear mean and its basis variance."""
        Z = Z if spec else Z[:0]
        L = psd_safe_cholesky(cross_kernel(spec, Z, Z))
        P = torch.linalg.solve_triangular(L, cross_kernel(spec, Z, X), upper=False)  # (m, n)
        lam, U = torch.linalg.eigh(P @ P.T)
        lam = lam.clamp_min(0.0)
        G = torch.linalg.solve_triangular(L.T, U, upper=True)  # L^-T U
        t = Y.shape[1]

        def S_inv(V: torch.Tensor, j: int) -> torch.Tensor:  # (Q + s_j I)^-1 V by Woodbury, V (n, k)
            s = noise[j]
            UtPV = U.T @ (P @ V)
            return (V - P.T @ (U @ (UtPV / (lam + s)[:, None]))) / s

        basis_SinvH = basis_Minv = None
        if basis_mean:
            H = basis(X)
            SinvH = [S_inv(H, j) for j in range(t)]
            mean_A, mean_c, basis_Minv = gls_linear_mean(H, SinvH, Y, shared, Y.numel() if select_mean else None)
            # rho = h* - H^T S^-1 P^T L^-1 k*: (L^-T P S^-1 H) per output, stacked (m, t p)
            basis_SinvH = torch.cat([torch.linalg.solve_triangular(L.T, P @ B, upper=True) for B in SinvH], 1)
        R = Y - X @ mean_A.T - mean_c
        UtPR = U.T @ (P @ R)  # (m, t)
        a = G @ (UtPR / (lam[:, None] + noise[None, :]))  # Sigma_t K_mn r_t / s_t = G (lam + s_t)^-1 U^T P r_t
        w = lam[:, None] / (lam[:, None] + noise[None, :])  # (m, t)
        return cls(Z, spec, noise, mean_A, mean_c, a, G, w, basis_SinvH, basis_Minv)

    @classmethod
    def svgp(cls, model: "SVGPModel", spec: KernelSpec, noise: torch.Tensor, mean_A: torch.Tensor,
             mean_c: torch.Tensor) -> "SparsePosterior":
        """The posterior of a trained ``SVGPModel`` (``svgp.py``): a_t = L^-T mu_t and
        W_t = L^-T (I - S_t) L^-1 = G_t diag(w_t) G_t^T from the eigenpairs of I - S_t, with L
        the Cholesky factor of K_mm plus the strategy's jitter."""
        strategy = model.base_strategy
        Z = strategy.inducing_points.detach().clone()
        q = strategy._variational_distribution
        mu = q.variational_mean.detach()  # (t, m)
        C = q.chol_variational_covar.detach().tril()
        eye = torch.eye(len(Z), dtype=Z.dtype)
        L = psd_safe_cholesky(cross_kernel(spec, Z, Z) + strategy.jitter_val * eye)
        w, V = torch.linalg.eigh(eye - C @ C.transpose(-2, -1))  # (t, m), (t, m, m)
        G = torch.linalg.solve_triangular(L.T, V, upper=True)  # L^-T V_t
        a = torch.linalg.solve_triangular(L.T, mu.T, upper=True)  # (m, t)
        return cls(Z, spec, noise, mean_A, mean_c, a, G, w.T)
