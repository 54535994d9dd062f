"""Fast exact MOGPR training: the exact negative log marginal likelihood and its gradients
without autograd through the n x n kernel evaluation.

With B = I the 3n x 3n system splits into one n x n system per output, and all outputs share
``K = sum_k s_k c_k(X, X)``; output t sees ``S_t = K + sigma_t^2 I`` (one distinct sigma for
``shared`` noise, three for ``per_task``). For residual targets r_t = y_t - m(X):

    NLL = sum_t [ 1/2 r_t^T S_t^-1 r_t + 1/2 log|S_t| ] + (t n / 2) log(2 pi)      (R&W eq. 5.8)
    dNLL/dK = W = 1/2 sum_t (S_t^-1 - a_t a_t^T),  a_t = S_t^-1 r_t                (R&W eq. 5.9)
    dNLL/dsigma_t^2 = 1/2 (tr S_t^-1 - a_t^T a_t)

and each hyperparameter's gradient is ``sum_ij W_ij dK_ij/dtheta`` in closed form. For an ARD
lengthscale the sum over pairs of ``A_ij (x_im - x_jm)^2`` reduces to matrix-vector products,
``2 (sum_i x_im^2 (A 1)_i - x_m^T A x_m)``, so no per-dimension n x n tensor is formed. The
costs per iteration are one Cholesky and one inverse per distinct noise level (the bound the
benchmark compares against) plus a few elementwise passes over n x n.
"""

from __future__ import annotations

import math

import torch

SQRT3 = math.sqrt(3.0)
#: Time of a matrix-product flop relative to a Cholesky or inverse flop: measured by
#: ``benchmarks/missing_beams.py`` (A-KIT, n = 4400, 2 cores): ``Direct`` / ``Downdated`` time is
#: 1.24 at 25% missing rows per output and 0.88 at 30%; this cost puts the switch at 25%,
#: ``4 (1 - 0.25)^3 = 1 + 8 * 0.25 * cost``, on the safe side of the measured crossover.
GEMM_FLOP_COST = 1.0 / 3.0


class Workspace:
    """Preallocated n x n buffers reused across iterations: a fresh 155 MB tensor (n = 4400,
    float64) costs ~0.1 s in page faults, more than the arithmetic done in it. One forward and
    its backward use a workspace at a time."""

    def __init__(self, n: int, dtype: torch.dtype = torch.float64, cols: int | None = None):
        self.shape, self.dtype, self.buffers = (n, n if cols is None else cols), dtype, {}

    def __call__(self, name: str) -> torch.Tensor:
        if name not in self.buffers:
            self.buffers[name] = torch.empty(self.shape, dtype=self.dtype)
        return self.buffers[name]


def sq_dist(A: torch.Tensor, B: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """Squared Euclidean distances between the rows of A (n, d) and B (m, d) into ``out`` (n, m), >= 0."""
    torch.addmm((A * A).sum(1)[:, None], A, B.T, alpha=-2.0, out=out)
    return out.add_((B * B).sum(1)[None, :]).clamp_min_(0.0)


def pair_sq_sum(A: torch.Tensor, X1: torch.Tensor, X2: torch.Tensor) -> torch.Tensor:
    """``sum_ij A_ij (x1_im - x2_jm)^2`` per input dimension m, for A (n1, n2). ``-> (d,)``."""
    return ((X1 * X1) * A.sum(1, keepdim=True)).sum(0) + ((X2 * X2) * A.sum(0)[:, None]).sum(0) \
        - 2.0 * (X1 * (A @ X2)).sum(0)


def dot(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """``sum_ij A_ij B_ij`` without a temporary."""
    return torch.dot(A.view(-1), B.view(-1))


class KernelTerm:
    """One ``s * c(X1, X2)`` term: forward adds it into K and keeps what backward needs in its
    workspace buffers (prefixed by the term's index)."""

    def __init__(self, kind: str, index: int, ws: Workspace):
        self.kind, self.ws, self.key = kind, ws, f"{index}:"

    def buf(self, name: str) -> torch.Tensor:
        return self.ws(self.key + name)

    def forward(self, X1: torch.Tensor, X2: torch.Tensor, ls: torch.Tensor, s: float, alpha: float | None,
                K: torch.Tensor) -> None:
        r2 = sq_dist(X1 / ls, X2 / ls, self.buf("a"))
        if self.kind == "rbf":
            E = r2.mul_(-0.5).exp_()  # E = exp(-r^2 / 2), kept in "a"
            K.add_(E, alpha=s)
        elif self.kind == "matern32":
            r = r2.sqrt_()  # r, kept in "a"
            E = torch.mul(r, -SQRT3, out=self.buf("b")).exp_()  # E = exp(-sqrt3 r), kept in "b"
            K.add_(E, alpha=s).addcmul_(r, E, value=s * SQRT3)  # s (1 + sqrt3 r) E
        else:  # rq
            u = r2.div_(2.0 * alpha).add_(1.0)  # u = 1 + r^2 / (2 alpha), kept in "a"
            P = torch.log(u, out=self.buf("b")).mul_(-alpha).exp_()  # P = u^-alpha, kept in "b"
            K.add_(P, alpha=s)

    def backward(self, X1: torch.Tensor, X2: torch.Tensor, ls: torch.Tensor, s: float, alpha: float | None,
                 W: torch.Tensor, A: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Gradients of ``sum_ij W_ij K_ij`` w.r.t. lengthscale (shape of ls), s and alpha. ``A``
        is scratch space; it is left holding ``-2 W * dK/dr^2``, from which the gradients w.r.t.
        the inputs follow (``CrossKernel``)."""
        g_alpha = None
        if self.kind == "rbf":
            torch.mul(W, self.buf("a"), out=A)
            g_s = A.sum()
            A.mul_(s)  # dK/dl_m = s E d_m^2 / l_m^3
        elif self.kind == "matern32":
            torch.mul(W, self.buf("b"), out=A)
            g_s = A.sum() + SQRT3 * dot(A, self.buf("a"))  # sum W (1 + sqrt3 r) E
            A.mul_(3.0 * s)  # dK/dl_m = 3 s E d_m^2 / l_m^3
        else:
            u = self.buf("a")
            torch.mul(W, self.buf("b"), out=A)
            g_s = A.sum()
            log_u = torch.log(u, out=self.ws("log_u"))  # scratch shared by the terms: backward keeps P
            dot_log = dot(A, log_u)
            A.div_(u)
            # dK/dalpha = s u^-alpha (1 - 1/u - log u)
            g_alpha = s * (g_s - A.sum() - dot_log)
            A.mul_(s)  # dK/dl_m = s u^(-alpha-1) d_m^2 / l_m^3
        g_ls = pair_sq_sum(A, X1, X2) / ls.reshape(-1) ** 3
        g_ls = g_ls.sum().reshape(ls.shape) if ls.numel() == 1 else g_ls.reshape(ls.shape)
        return g_ls, g_s, g_alpha


def add_terms(X1: torch.Tensor, X2: torch.Tensor, kinds: tuple[str, ...], ws: Workspace,
              hyper: tuple[torch.Tensor, ...], K: torch.Tensor) -> tuple[list[KernelTerm], list[tuple]]:
    """Add every kernel term ``s_k c_k(X1, X2)`` into K; ``hyper`` holds per kind (lengthscale,
    outputscale, [alpha for rq]). Returns the terms (their backward state is in ``ws``) and per
    term (lengthscale, s, alpha, shape of its last hyperparameter), for the backward passes."""
    terms, params, i = [], [], 0
    for j, kind in enumerate(kinds):
        ls, s = hyper[i], float(hyper[i + 1])
        alpha = float(hyper[i + 2]) if kind == "rq" else None
        i += 3 if kind == "rq" else 2
        term = KernelTerm(kind, j, ws)
        term.forward(X1, X2, ls, s, alpha, K)
        terms.append(term)
        params.append((ls, s, alpha, hyper[i - 1].shape))
    return terms, params


class ExactNLL(torch.autograd.Function):
    """``NLL(X, R, noise, shared, kinds, workspace, hyper...)``: X (n, d) inputs, R (n, t)
    residual targets (NaN where an output is not observed: each output then uses its own
    rows), noise (t,) total noise variance per output (``shared``: only noise[0] is used);
    ``kinds`` names the kernels and ``hyper`` holds for each (lengthscale (1, d) or (1, 1),
    outputscale (), [alpha (1,)] for rq). Returns the total NLL; gpytorch's
    ExactMarginalLogLikelihood is ``-NLL / (n t)`` (with NaN targets masked, its
    ``observation_nan_policy("mask")``). The factorisations are ``Direct`` (one per noise
    level, or per output on its own rows) or, for shared noise with a few missing rows per
    output, one ``Downdated``, whichever ``downdate_is_cheaper`` says costs fewer flops."""

    @staticmethod
    def forward(ctx, X, R, noise, shared: bool, kinds: tuple[str, ...], ws: Workspace, *hyper):
        K = ws("K").zero_()
        terms, params = add_terms(X, X, kinds, ws, hyper, K)
        if shared and downdate_is_cheaper(R):
            factors = [Downdated(K, R, float(noise[0]), ws)]
        else:
            factors = [Direct(K, cols, float(noise[j]), idx, ws, j) for j, cols, idx in observed_groups(R, shared)]
        ctx.terms, ctx.params, ctx.factors, ctx.shared, ctx.ws, ctx.t = terms, params, factors, shared, ws, R.shape[1]
        ctx.save_for_backward(X)
        return torch.tensor(sum(f.nll for f in factors), dtype=X.dtype)

    @staticmethod
    def backward(ctx, grad):
        (X,) = ctx.saved_tensors
        W, scratch = ctx.ws("K").zero_(), ctx.ws("A")  # K itself is no longer needed
        g_noise = torch.stack([f.backward(W, scratch) for f in ctx.factors])
        if ctx.shared:  # noise (t,) was expanded from one value
            g_noise = (g_noise.sum() / ctx.t).expand(ctx.t)
        grads = []
        for term, (ls, s, alpha, last_shape) in zip(ctx.terms, ctx.params):
            g_ls, g_s, g_alpha = term.backward(X, X, ls, s, alpha, W, scratch)
            grads += [grad * g_ls, grad * g_s] + ([grad * g_alpha.reshape(last_shape)] if term.kind == "rq" else [])
        return (None, None, grad * g_noise, None, None, None, *grads)


class Direct:
    """Outputs ``cols`` (n_o, k) with one noise level on their own Cholesky of
    ``S = K + sigma^2 I`` over their observed rows ``idx`` (None: all n rows): their NLL terms
    (R&W eq. 5.8); backward adds their part of W and returns their dNLL/dsigma^2 (eq. 5.9)."""

    def __init__(self, K: torch.Tensor, cols: torch.Tensor, noise: float, idx: torch.Tensor | None,
                 ws: Workspace, j: int):
        L = ws(f"L{j}").copy_(K) if idx is None else K[idx][:, idx]
        L.diagonal().add_(noise)
        torch.linalg.cholesky(L, out=L)
        self.L, self.idx, self.a = L, idx, torch.cholesky_solve(cols, L)
        self.nll = 0.5 * float((cols * self.a).sum()) + cols.shape[1] * float(torch.log(torch.diagonal(L)).sum()) \
            + 0.5 * cols.numel() * math.log(2 * math.pi)

    def backward(self, W: torch.Tensor, scratch: torch.Tensor) -> torch.Tensor:
        a, idx = self.a, self.idx
        S_inv = torch.cholesky_inverse(self.L, out=scratch) if idx is None else torch.cholesky_inverse(self.L)
        weight = a.shape[1]  # outputs sharing this noise level (and these rows)
        if idx is None:
            W.add_(S_inv, alpha=0.5 * weight).addmm_(a, a.T, alpha=-0.5)
        else:  # the observed rows' block of W
            W[idx[:, None], idx[None, :]] += 0.5 * weight * S_inv - 0.5 * a @ a.T
        return 0.5 * (weight * torch.diagonal(S_inv).sum() - (a * a).sum())


class Downdated:
    """All t outputs with one noise level, each missing some rows, from one factorisation of
    ``S = K + sigma^2 I`` on all n rows (block inversion). For an output missing the rows M,
    with ``C = S^-1[:, M]`` and ``D = S^-1[M, M]``:

        S_OO^-1, embedded in n x n (zero on M):  G = S^-1 - C D^-1 C^T,
        log|S_OO| = log|S| + log|D|,             a = G r  (r zero on M),

    so an output costs one (n, m) x (m, n) product instead of its own Cholesky and inverse;
    W = 1/2 sum_t (G_t - a_t a_t^T) and dNLL/dsigma^2 = 1/2 sum_t (tr G_t - a_t^T a_t)
    (R&W eq. 5.9). ``S^-1`` is kept in the workspace's "A" buffer until backward has used it."""

    def __init__(self, K: torch.Tensor, R: torch.Tensor, noise: float, ws: Workspace):
        L = ws("L0").copy_(K)
        L.diagonal().add_(noise)
        torch.linalg.cholesky(L, out=L)
        self.S_inv = torch.cholesky_inverse(L, out=ws("A"))
        logdet_S = 2.0 * float(torch.log(torch.diagonal(L)).sum())
        observed = torch.isfinite(R)
        r = torch.where(observed, R, torch.zeros((), dtype=R.dtype))
        self.a, self.C, self.B = self.S_inv @ r, [], []  # a (n, t); per output C (n, m), B = D^-1 C^T
        self.nll = 0.5 * int(observed.sum()) * math.log(2 * math.pi)
        for j in range(R.shape[1]):
            M = torch.nonzero(~observed[:, j]).reshape(-1)
            logdet = logdet_S
            if len(M):
                C = self.S_inv[:, M]
                L_D = torch.linalg.cholesky(C[M])
                B = torch.cholesky_solve(C.T, L_D)
                self.a[:, j] -= C @ (B @ r[:, j])
                logdet += 2.0 * float(torch.log(torch.diagonal(L_D)).sum())
                self.C.append(C)
                self.B.append(B)
            self.nll += 0.5 * float(r[:, j] @ self.a[:, j]) + 0.5 * logdet

    def backward(self, W: torch.Tensor, scratch: torch.Tensor) -> torch.Tensor:
        t = self.a.shape[1]
        trace = t * torch.diagonal(self.S_inv).sum()
        W.add_(self.S_inv, alpha=0.5 * t).addmm_(self.a, self.a.T, alpha=-0.5)  # S_inv is "A": used up here
        for C, B in zip(self.C, self.B):
            W.addmm_(C, B, alpha=-0.5)
            trace = trace - (C * B.T).sum()  # tr(C D^-1 C^T)
        return 0.5 * (trace - (self.a * self.a).sum())


def downdate_is_cheaper(R: torch.Tensor) -> bool:
    """Whether one ``Downdated`` costs less than a ``Direct`` per output, for targets R (n, t),
    NaN where not observed: Cholesky (n^3 / 3) and inverse (2 n^3 / 3) of all n rows plus a
    2 n^2 m flop product per output missing m rows, at ``GEMM_FLOP_COST``, against n_o^3 per
    output on its n_o = n - m rows. With 4 outputs: downdate up to about a quarter missing;
    complete targets are one ``Direct`` for all outputs (``observed_groups``), never downdated."""
    n = R.shape[0]
    missing = (~torch.isfinite(R)).sum(0).tolist()
    return any(missing) and n**3 + GEMM_FLOP_COST * sum(2 * n * n * m for m in missing) < sum((n - m) ** 3 for m in missing)


def observed_groups(R: torch.Tensor, shared: bool) -> list[tuple[int, torch.Tensor, torch.Tensor | None]]:
    """The factorisations ``ExactNLL`` needs for targets R (n, t), NaN where not observed: per
    group (the noise index, its columns over its rows, the row indices or None for all rows).
    Complete targets with one noise level are one group; otherwise each output is one, on
    the rows where it is observed (a missing target is the noise -> infinity limit)."""
    observed = torch.isfinite(R)
    if bool(observed.all()):
        return [(0, R, None)] if shared else [(j, R[:, j:j + 1], None) for j in range(R.shape[1])]
    groups = []
    for j in range(R.shape[1]):
        idx = torch.nonzero(observed[:, j]).reshape(-1)
        groups.append((0 if shared else j, R[idx, j:j + 1], idx))
    return groups


class CrossKernel(torch.autograd.Function):
    """``K = sum_k s_k c_k(X1, X2)`` (n1, n2) with analytic gradients w.r.t. X2 and the
    hyperparameters (X1 is data: no gradient), the terms of ``ExactNLL`` on two input sets; for
    the sparse bound's K_nm. ``hyper`` as in ``ExactNLL``; ``ws`` has (n1, n2) buffers.

    With ``A = -2 G * dK/dr^2`` for the incoming gradient G (``KernelTerm.backward``) and
    ``r^2 = sum_m (x1_m - x2_m)^2 / l_m^2``: ``dL/dx2_jm = ((A^T X1)_jm - (A^T 1)_j x2_jm) / l_m^2``."""

    @staticmethod
    def forward(ctx, X1, X2, kinds: tuple[str, ...], ws: Workspace, *hyper):
        K = torch.zeros(X1.shape[0], X2.shape[0], dtype=X1.dtype)
        terms, params = add_terms(X1, X2, kinds, ws, hyper, K)
        ctx.terms, ctx.params, ctx.ws = terms, params, ws
        ctx.save_for_backward(X1, X2)
        return K

    @staticmethod
    def backward(ctx, G):
        X1, X2 = ctx.saved_tensors
        A = ctx.ws("A")
        grads, g_X2 = [], torch.zeros_like(X2) if ctx.needs_input_grad[1] else None
        for term, (ls, s, alpha, last_shape) in zip(ctx.terms, ctx.params):
            g_ls, g_s, g_alpha = term.backward(X1, X2, ls, s, alpha, G, A)
            grads += [g_ls, g_s] + ([g_alpha.reshape(last_shape)] if term.kind == "rq" else [])
            if g_X2 is not None:
                g_X2 += (A.T @ X1 - A.sum(0)[:, None] * X2) / ls.reshape(1, -1) ** 2
        return (None, g_X2, None, None, *grads)
