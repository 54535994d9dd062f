"""Posterior of the trained MOGPR, precomputed for fast prediction (eqs. (mean_gpr), (cov_gpr)).

Outputs are independent (B = I), so per output t with ``S_t = K + sigma_t^2 I``:

    mean_t(x*) = m_t(x*) + k*^T S_t^-1 r_t                      (eq. (mean_gpr))
    var_t(x*)  = k** - k*^T S_t^-1 k*   (+ sigma_t^2, predictive) (eq. (cov_gpr))

The exact variance costs O(n^2) per ping. The cache keeps the top-q eigenpairs ``K ~ V L V^T``
(randomised eigendecomposition with one power iteration, Halko et al. 2011, alg. 4.4 + 5.3),
which serve every noise level at once. With c_j = v_j^T k*,

    k*^T S_t^-1 k* = sum_{j<=q} c_j^2 / (l_j + sigma_t^2) + sum_{j>q} c_j^2 / (l_j + sigma_t^2)
                  >= sum_{j<=q} c_j^2 / (l_j + sigma_t^2) + (|k*|^2 - sum_{j<=q} c_j^2) / (l_q + sigma_t^2)

since every dropped eigenvalue is at most l_q. The cache uses the right-hand side, so its
latent variance is an upper bound on the exact one (up to the accuracy of the eigenpairs), at
O(n q) per ping.
"""

from __future__ import annotations

import torch

from dvlprob.estimators.mogpr.fast import SQRT3

KernelSpec = list[tuple[str, torch.Tensor, float, float | None]]  # kind, lengthscale (1, d), outputscale, alpha


def cross_kernel(spec: KernelSpec, A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """``sum_k s_k c_k(A, B)``, (m, n), for the kernel terms in ``spec``."""
    out = torch.zeros(A.shape[0], B.shape[0], dtype=A.dtype)
    for kind, ls, s, alpha in spec:
        r2 = torch.cdist(A / ls, B / ls).square_()
        if kind == "rbf":
            out.add_(r2.mul_(-0.5).exp_(), alpha=s)
        elif kind == "matern32":
            r = r2.sqrt_().mul_(SQRT3)
            out.add_((1.0 + r) * torch.exp(-r), alpha=s)
        else:
            out.add_(r2.div_(2.0 * alpha).add_(1.0).pow_(-alpha), alpha=s)
    return out


class PosteriorCache:
    """Everything prediction needs: training inputs X (n, d), kernel spec, the mean weights
    (A (t, d), c (t,)), a = S_t^-1 r_t (n, t), noise (t,), and either the Cholesky factors of
    S_t (``rank=0``, exact) or the top-``rank`` eigenpairs of K."""

    def __init__(self, X: torch.Tensor, R: torch.Tensor, spec: KernelSpec, noise: torch.Tensor,
                 mean_A: torch.Tensor, mean_c: torch.Tensor, rank: int, seed: int = 0):
        self.X, self.spec, self.noise, self.mean_A, self.mean_c = X, spec, noise, mean_A, mean_c
        n = X.shape[0]
        K = cross_kernel(spec, X, X)
        self.prior_var = sum(s for _, _, s, _ in spec)  # k(x, x) of every stationary term
        eye = torch.eye(n, dtype=X.dtype)
        self.chol = [torch.linalg.cholesky(K + float(s) * eye) for s in noise]
        self.a = torch.cat([torch.cholesky_solve(R[:, t:t + 1], L) for t, L in enumerate(self.chol)], 1)
        self.rank = min(rank, n)
        if self.rank:
            self.V, self.lam = top_eigenpairs(K, self.rank, seed)
            self.chol = []  # the exact factors are not kept for the cached path

    def predict(self, Xs: torch.Tensor, predictive: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and variance per output at inputs Xs (m, d): ``(m, t), (m, t)``."""
        Ks = cross_kernel(self.spec, Xs, self.X)  # (m, n)
        mean = Xs @ self.mean_A.T + self.mean_c + Ks @ self.a
        if self.rank:
            c2 = (Ks @ self.V).square_()  # (m, q)
            reduction = c2 @ torch.reciprocal(self.lam[:, None] + self.noise[None, :])  # (m, t)
            tail = ((Ks * Ks).sum(1) - c2.sum(1)).clamp_min_(0.0)  # |k*|^2 outside the top-q space
            reduction += tail[:, None] / (self.lam[-1] + self.noise[None, :])
        else:
            reduction = torch.stack([torch.linalg.solve_triangular(L, Ks.T, upper=False).square_().sum(0)
                                     for L in self.chol], 1)
        var = (self.prior_var - reduction).clamp_min_(0.0)
        return mean, var + self.noise if predictive else var


def top_eigenpairs(K: torch.Tensor, q: int, seed: int, oversample: int = 16) -> tuple[torch.Tensor, torch.Tensor]:
    """Top-q eigenpairs of a symmetric PSD K (n, n) by a randomised range finder with one power
    iteration; returns V (n, q) orthonormal and the eigenvalues (q,), descending."""
    n = K.shape[0]
    p = min(n, q + oversample)
    omega = torch.randn(n, p, dtype=K.dtype, generator=torch.Generator().manual_seed(seed))
    Q, _ = torch.linalg.qr(K @ omega)
    Q, _ = torch.linalg.qr(K @ Q)
    lam, U = torch.linalg.eigh(Q.T @ K @ Q)
    order = torch.argsort(lam, descending=True)[:q]
    return Q @ U[:, order], lam[order].clamp_min(0.0)
