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

import math
from typing import NamedTuple

import numpy as np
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


class Posterior:
    """Prediction from support points, in numpy (a ping's few dozen small operations cost ~1-4 us
    each in numpy and 5-20 us in torch; batches use the same BLAS products): ``X`` (s, d) are
    the training inputs (exact) or the inducing points (sparse), ``a`` (s, t) the weights of
    the mean, ``mean_A`` (t, d) and ``mean_c`` (t,) the linear mean, ``noise`` (t,), and
    optionally the explicit-basis terms ``basis_SinvH`` (s, t p) and ``basis_Minv`` (t, p, p)
    (see ``PosteriorCache``). Subclasses compute these in torch, pass them to ``__init__`` and
    give the variance reduction ``k*^T W_t k*`` for cross-covariances k* to the support points.
    Inputs and outputs of the prediction methods are float64 numpy arrays. An empty spec (every
    term dropped by ``gp.select_terms``) leaves the linear mean and its basis variance."""

    def __init__(self, X: torch.Tensor, spec: KernelSpec, noise: torch.Tensor, mean_A: torch.Tensor,
                 mean_c: torch.Tensor, a: torch.Tensor, basis_SinvH: torch.Tensor | None = None,
                 basis_Minv: torch.Tensor | None = None):
        self.spec = spec
        self.X, self.noise, self.mean_A, self.mean_c, self.a = (numpy(v) for v in (X, noise, mean_A, mean_c, a))
        self.basis_SinvH = None if basis_SinvH is None else numpy(basis_SinvH)
        self.basis_Minv = None if basis_Minv is None else numpy(basis_Minv)
        self.prior_var = sum(s for _, _, s, _ in spec)  # k(x, x) of every stationary term
        d = self.X.shape[1]
        self.inv_l = np.array([np.broadcast_to(numpy(ls).reshape(-1), (d,)) for _, ls, _, _ in spec]).reshape(-1, d) ** -1.0  # (terms, d)
        self.Xl = self.X[None] * self.inv_l[:, None, :]  # support points scaled per term (terms, s, d)
        self.XlT = np.ascontiguousarray(self.Xl.transpose(0, 2, 1))
        self.Xl_sq = (self.Xl ** 2).sum(-1)[:, None, :]  # (terms, 1, s)
        n, t = self.a.shape
        self.a_x = np.concatenate([self.a, (self.a[:, :, None] * self.X[:, None, :]).reshape(n, t * d)], 1)  # [a, a x]

    def reduction(self, Ks: np.ndarray) -> np.ndarray:
        """``k*^T W_t k*`` per output for cross-covariances Ks (m, s): ``(m, t)``."""
        raise NotImplementedError

    def sq_dists(self, Xs: np.ndarray) -> np.ndarray:
        """Scaled squared distances ``r_k^2 = |(x* - x_j) / l_k|^2`` from inputs Xs (m, d) to the
        support points, every kernel term in one batched product: ``(terms, m, s)``."""
        xl = Xs[None] * self.inv_l[:, None, :]  # (terms, m, d)
        r2 = np.matmul(xl, self.XlT)
        r2 *= -2.0
        r2 += self.Xl_sq
        r2 += (xl * xl).sum(-1, keepdims=True)
        return np.maximum(r2, 0.0, out=r2)

    def kernel_terms(self, Xs: np.ndarray, slopes: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """Each term's cross-covariance ``s_k c_k(x*, x_j)`` (terms, m, s) and, with ``slopes``,
        ``w_k = -2 s_k dc_k / dr^2``: s exp(-r^2/2) (RBF), 3 s exp(-sqrt3 r) (Matern 3/2),
        s (1 + r^2 / (2 alpha))^(-alpha-1) (RQ)."""
        r2 = self.sq_dists(Xs)
        k = np.empty_like(r2)
        w = np.empty_like(r2) if slopes else None
        for i, (kind, _, s, alpha) in enumerate(self.spec):
            if kind == "rbf":
                np.exp(r2[i] * -0.5, out=k[i])
                k[i] *= s
                if slopes:
                    w[i] = k[i]
            elif kind == "matern32":
                r = np.sqrt(r2[i], out=r2[i])
                r *= SQRT3
                e = np.exp(-r)
                e *= s
                np.multiply(r + 1.0, e, out=k[i])
                if slopes:
                    np.multiply(e, 3.0, out=w[i])
            else:
                u = r2[i]
                u *= 1.0 / (2.0 * alpha)
                u += 1.0
                np.exp(np.log(u) * -alpha, out=k[i])  # u^-alpha, faster than power
                k[i] *= s
                if slopes:
                    np.divide(k[i], u, out=w[i])
        return k, w

    def mean(self, Xs: np.ndarray) -> np.ndarray:
        """Latent mean per output at inputs Xs (m, d), without the variance: ``(m, t)``."""
        return Xs @ self.mean_A.T + self.mean_c + self.kernel_terms(Xs)[0].sum(0) @ self.a

    def predict(self, Xs: np.ndarray, predictive: bool) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance per output at inputs Xs (m, d): ``(m, t), (m, t)``."""
        Ks = self.kernel_terms(Xs)[0].sum(0)  # (m, s)
        mean = Xs @ self.mean_A.T + self.mean_c + Ks @ self.a
        var = self.latent_variance(Xs, Ks)
        return mean, var + self.noise if predictive else var

    def latent_variance(self, Xs: np.ndarray, Ks: np.ndarray) -> np.ndarray:
        """``k** - k*^T S_t^-1 k*`` (plus the basis term with ``basis_mean``) per output at
        inputs Xs (m, d) with cross-covariances Ks (m, s): ``(m, t)``."""
        var = np.maximum(self.prior_var - self.reduction(Ks), 0.0)
        if self.basis_SinvH is not None:
            h = basis(Xs)  # (m, p)
            rho = h[:, None, :] - (Ks @ self.basis_SinvH).reshape(len(Xs), -1, h.shape[1])  # (m, t, p)
            var += (rho[:, :, :, None] * self.basis_Minv[None] * rho[:, :, None, :]).sum((2, 3))
        return var

    def predict_with_jacobian(self, Xs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Latent mean (m, t), latent variance (m, t) and the mean's Jacobian d mean_t / d x
        (m, t, d) at inputs Xs (m, d).

        Each kernel term k has ``dc_k(x*, x_j)/dx* = -w_k(r) (x* - x_j) / l_k^2`` (w from
        ``kernel_terms``), so ``sum_j w_kj a_jt (x* - x_j) = x* (w_k a)_t - (w_k [a_t x_j])``: all
        terms in one product with the precomputed ``[a, a x]`` (s, t + t d)."""
        m, d, t = Xs.shape[0], Xs.shape[1], self.a.shape[1]
        k, w = self.kernel_terms(Xs, slopes=True)
        Ks = k.sum(0)  # (m, s)
        G = (w @ self.a_x).transpose(1, 0, 2)  # (m, terms, t + t d)
        # sum over terms of 1/l_k^2 * (x* (w_k a) - (w_k a x)), per output t and input d
        inner = Xs[:, None, None, :] * G[:, :, :t, None] - G[:, :, t:].reshape(m, -1, t, d)
        jac = self.mean_A - (inner * (self.inv_l ** 2)[None, :, None, :]).sum(1)
        mean = Xs @ self.mean_A.T + self.mean_c + Ks @ self.a
        return mean, self.latent_variance(Xs, Ks), jac


class PosteriorCache(Posterior):
    """The exact posterior: training inputs X (n, d), kernel spec, the linear mean
    (A (t, d), c (t,)), a = S_t^-1 (y_t - m(X)) (n, t), noise (t,), and either the inverse
    Cholesky factors of S_t (``rank=0``, exact) or the top-``rank`` eigenpairs of K.

    ``basis_mean=True`` treats the linear mean as explicit basis functions h(x) = [x, 1] with a
    vague prior (Rasmussen & Williams 2006, sec. 2.7, eqs. 2.41-2.42): the given mean is
    replaced by the generalised-least-squares estimate ``beta_t = (H^T S_t^-1 H)^-1 H^T S_t^-1 y_t``
    and the latent variance gains its uncertainty, ``rho^T (H^T S_t^-1 H)^-1 rho`` with
    ``rho = h(x*) - H^T S_t^-1 k*``, which grows where the linear mean extrapolates; ``shared``
    estimates weights common to the outputs instead (``gls_linear_mean``; ``select_mean`` keeps
    only the shared weights the data support).

    NaN targets are unobserved: each output is then the GP on its own rows (the limit of an
    infinite noise on the missing entries), with its own factor or eigenpairs."""

    def __init__(self, X: torch.Tensor, Y: torch.Tensor, spec: KernelSpec, noise: torch.Tensor,
                 mean_A: torch.Tensor, mean_c: torch.Tensor, rank: int, seed: int = 0, basis_mean: bool = False,
                 shared: SharedBasis | None = None, select_mean: bool = False):
        n, t = Y.shape
        K = cross_kernel(spec, X, X)
        observed = torch.isfinite(Y)
        # the rows of each output (None: all), and one factorisation per distinct (noise, rows)
        self.rows = None if bool(observed.all()) else [torch.nonzero(observed[:, j]).reshape(-1) for j in range(t)]
        rows = self.rows or [None] * t
        keys = [(float(noise[j]), None if r is None else tuple(r.tolist())) for j, r in enumerate(rows)]
        levels = {}
        for key, r in zip(keys, rows):
            if key not in levels:
                Kr = K if r is None else K[r][:, r]
                levels[key] = torch.linalg.cholesky(Kr + key[0] * torch.eye(len(Kr), dtype=X.dtype))
        chol = [levels[key] for key in keys]

        def solve(j: int, V: torch.Tensor) -> torch.Tensor:
            """S_t^-1 V on output j's rows, zero on the others."""
            if rows[j] is None:
                return torch.cholesky_solve(V, chol[j])
            out = torch.zeros(n, V.shape[1], dtype=V.dtype)
            out[rows[j]] = torch.cholesky_solve(V[rows[j]], chol[j])
            return out

        Y0 = torch.where(observed, Y, 0.0)  # unobserved targets meet zero rows of S_t^-1
        SinvH = M = None
        if basis_mean:
            H = basis(X)  # (n, p)
            SinvH = [solve(j, H) for j in range(t)]
            mean_A, mean_c, M = gls_linear_mean(H, SinvH, Y0, shared, int(observed.sum()) if select_mean else None)
            SinvH = torch.cat(SinvH, 1)  # (n, t p)
        R = Y0 - X @ mean_A.T - mean_c
        a = torch.cat([solve(j, R[:, j:j + 1]) for j in range(t)], 1)
        if not spec:  # no kernel terms (gp.select_terms): the linear mean alone, no support points
            super().__init__(X[:0], spec, noise, mean_A, mean_c, a[:0], None if SinvH is None else SinvH[:0], M)
            self.rank, self.cols, self.chol_inv = 0, None, [np.zeros((0, 0))] * t
            return
        super().__init__(X, spec, noise, mean_A, mean_c, a, SinvH, M)
        self.rank = min(rank, n)
        self.cols = None if self.rows is None else [numpy(r).astype(np.int64) for r in self.rows]
        if self.rank:  # the top eigenpairs of K, or of each output's rows when they differ
            blocks = [K] if self.rows is None else [K[r][:, r] for r in self.rows]
            self.eig = [tuple(numpy(x) for x in top_eigenpairs(B, min(self.rank, len(B)), seed)) for B in blocks]
        else:  # L_t^-1, so that k*^T S_t^-1 k* = |L_t^-1 k*|^2 is one product per ping
            inverses = {key: numpy(torch.linalg.solve_triangular(L, torch.eye(len(L), dtype=X.dtype), upper=False))
                        for key, L in levels.items()}
            self.chol_inv = [inverses[key] for key in keys]

    def output_cols(self, Ks: np.ndarray, j: int) -> np.ndarray:
        """The cross-covariances to output j's own training rows (all of Ks when complete)."""
        return Ks if self.cols is None else Ks[:, self.cols[j]]

    def reduction(self, Ks: np.ndarray) -> np.ndarray:
        if not self.rank:
            return np.stack([((self.output_cols(Ks, j) @ Linv.T) ** 2).sum(1) for j, Linv in enumerate(self.chol_inv)], 1)
        if self.cols is None:  # one eigenbasis for all outputs
            return eigen_reduction(Ks, *self.eig[0], self.noise)
        return np.stack([eigen_reduction(self.output_cols(Ks, j), V, lam, self.noise[j:j + 1])[:, 0]
                         for j, (V, lam) in enumerate(self.eig)], 1)


def eigen_reduction(Ks: np.ndarray, V: np.ndarray, lam: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """``k*^T (K + s_t I)^-1 k*`` from the top eigenpairs V (n, q), lam (q,) of K, the part of k*
    outside their span at the smallest kept eigenvalue; Ks (m, n), noise s (t,) -> ``(m, t)``."""
    c2 = (Ks @ V) ** 2  # (m, q)
    tail = np.maximum((Ks * Ks).sum(1) - c2.sum(1), 0.0)  # |k*|^2 outside the top-q space
    return c2 @ (1.0 / (lam[:, None] + noise[None, :])) + tail[:, None] / (lam[-1] + noise[None, :])


def numpy(x: torch.Tensor | np.ndarray) -> np.ndarray:
    """A float64 numpy copy of a tensor or array."""
    return np.array(x.detach() if isinstance(x, torch.Tensor) else x, dtype=np.float64)


class SharedBasis(NamedTuple):
    """Linear-mean weights shared by the outputs: output t's weights in the basis h(x) = [x, 1]
    are ``beta_t = G[t] b + o[t] e_p`` for one vector b (q,): G (t, p, q), offsets o (t,)."""

    G: torch.Tensor
    o: torch.Tensor


def gls_linear_mean(H: torch.Tensor, SinvH: list[torch.Tensor], Y: torch.Tensor, shared: SharedBasis | None = None,
                    select_n: int | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Generalised least squares of the linear mean under each output's S_t (Rasmussen &
    Williams 2006, eq. 2.42), from H (n, p), S_t^-1 H (n, p) per output and Y (n, t):
    per output, ``beta_t = (H^T S_t^-1 H)^-1 H^T S_t^-1 y_t`` with covariance ``(H^T S_t^-1 H)^-1``;
    ``shared``: ``b = (sum_t G_t^T H^T S_t^-1 H G_t)^-1 sum_t G_t^T H^T S_t^-1 (y_t - o_t)``, each
    beta_t with covariance ``G_t M^-1 G_t^T``. ``select_n`` (the number of observed targets)
    zeroes the shared weights the data do not support (``supported_weights``). Returns A (t, d),
    c (t,), cov (t, p, p)."""
    M = torch.stack([H.T @ B for B in SinvH])  # H^T S_t^-1 H, (t, p, p)
    if shared is None:
        beta = torch.linalg.solve(M, torch.stack([B.T @ Y[:, j] for j, B in enumerate(SinvH)]))  # (t, p)
        cov = torch.linalg.inv(M)
    else:
        G, o = shared
        Mb = torch.einsum("tpq,tpr,trs->qs", G, M, G)
        rhs = torch.einsum("tpq,tp->q", G, torch.stack([B.T @ (Y[:, j] - o[j]) for j, B in enumerate(SinvH)]))
        keep = supported_weights(Mb, rhs, select_n) if select_n else torch.ones(len(rhs), dtype=torch.bool)
        cov_b = torch.zeros_like(Mb)
        cov_b[keep[:, None] & keep[None, :]] = torch.linalg.inv(Mb[keep][:, keep]).reshape(-1)
        b = cov_b @ rhs
        beta = G @ b
        beta[:, -1] += o
        cov = G @ cov_b @ G.transpose(1, 2)
    return beta[:, :-1], beta[:, -1], cov


def supported_weights(M: torch.Tensor, rhs: torch.Tensor, n: int) -> torch.Tensor:
    """Backward elimination of GLS weights ``b = M^-1 rhs`` by the Bayesian information criterion
    (Schwarz 1978): with the covariance known, leaving weight k out raises the NLL by
    ``z_k^2 / 2``, ``z_k = b_k / se_k``, so it stays while ``z_k^2 > log n``, n the observed
    targets. For eq. (eqn:7)'s common scale factor and bias: a scale factor within ~3 standard
    errors of 0 is 0, the LS assumption, instead of a noisy estimate that every ping repeats as
    a bias (A-KIT at n = 2,200, scale 0: -0.0005 +- 0.0006, i.e. 0.05% of the speed). Returns
    the kept mask (q,)."""
    keep = torch.ones(len(rhs), dtype=torch.bool)
    while keep.any():
        idx = torch.nonzero(keep).reshape(-1)
        cov = torch.linalg.inv(M[idx][:, idx])
        z2 = (cov @ rhs[idx]) ** 2 / torch.diagonal(cov)
        weakest = int(torch.argmin(z2))
        if float(z2[weakest]) > math.log(n):
            break
        keep[idx[weakest]] = False
    return keep


def basis(X: torch.Tensor | np.ndarray) -> torch.Tensor | np.ndarray:
    """The explicit basis functions h(x) = [x, 1] of the linear mean, ``(n, d + 1)``, for a
    tensor (training) or an array (prediction)."""
    if isinstance(X, torch.Tensor):
        return torch.cat([X, torch.ones(len(X), 1, dtype=X.dtype)], 1)
    return np.concatenate([X, np.ones((len(X), 1))], 1)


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
