"""The RTS smoother (dvlprob.nav.smoother) against references: the batch weighted least-squares
solution of a linear-Gaussian system, the random constant, and the smoothed covariance bound;
then over the INS/DVL filter on simulated missions."""

import numpy as np

from dvlprob.nav.ekf import INSDVLFilter
from dvlprob.nav.update import joseph_update
from dvlprob.nav.smoother import rts


def linear_system(seed, n=3, steps=25, q=1e-2):
    """x_k+1 = Phi x_k + w (Q = q I), z_k = H x_k + v (R), x_0 ~ N(m0, P0); a measurement at
    every epoch k = 1..steps, scalar or 2-vector alternately."""
    rng = np.random.default_rng(seed)
    Phi = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    Q, P0, m0 = q * np.eye(n), np.diag(rng.uniform(0.5, 2.0, n)), rng.standard_normal(n)
    Hs = [rng.standard_normal((1 + k % 2, n)) for k in range(steps)]
    Rs = [np.diag(rng.uniform(0.1, 0.5, len(H))) for H in Hs]
    x = m0 + np.linalg.cholesky(P0) @ rng.standard_normal(n)
    zs = []
    for H, R in zip(Hs, Rs):
        x = Phi @ x + (np.sqrt(q) * rng.standard_normal(n) if q else 0.0)
        zs.append(H @ x + np.sqrt(np.diag(R)) * rng.standard_normal(len(R)))
    return Phi, Q, P0, m0, Hs, Rs, zs


def closed_loop_filter(Phi, Q, P0, m0, Hs, Rs, zs):
    """The forward pass the way INSDVLFilter runs it: the nominal state carries the estimate, the
    error estimate (estimate minus truth) is fed back and reset. Returns the corrected states,
    P after and before each update, Phi per epoch and the corrections."""
    x, P = m0.copy(), P0.copy()
    out = {k: [] for k in ("x", "P", "P_prior", "Phi", "dx")}
    for H, R, z in zip(Hs, Rs, zs):
        x = Phi @ x
        P, _ = INSDVLFilter.propagate(P, Phi[None], Q[None])
        P_prior = P
        P, dx = joseph_update(P, H, R, H @ x - z)  # dz = h(x_hat) - z
        x = x - dx
        for k, v in (("x", x), ("P", P), ("P_prior", P_prior), ("Phi", Phi), ("dx", dx)):
            out[k].append(v)
    return {k: np.array(v) for k, v in out.items()}


def batch_wls(Phi, Q, P0, m0, Hs, Rs, zs):
    """argmin over x_0..x_N of |x_0 - m0|^2_P0 + sum |x_k - Phi x_k-1|^2_Q + sum |z_k - H x_k|^2_R,
    solved in one sparse-free normal-equation system; returns x_1..x_N."""
    n, N = len(m0), len(zs)
    rows, rhs, weights = [], [], []

    def add(blocks, value, cov):
        row = np.zeros((len(value), n * (N + 1)))
        for k, A in blocks:
            row[:, k * n:(k + 1) * n] += A
        rows.append(row), rhs.append(value), weights.append(np.linalg.inv(cov))

    add([(0, np.eye(n))], m0, P0)
    for k in range(1, N + 1):
        add([(k, np.eye(n)), (k - 1, -Phi)], np.zeros(n), Q)
        add([(k, Hs[k - 1])], zs[k - 1], Rs[k - 1])
    A = np.vstack(rows)
    W = np.zeros((len(A), len(A)))
    at = 0
    for w in weights:
        W[at:at + len(w), at:at + len(w)] = w
        at += len(w)
    x = np.linalg.solve(A.T @ W @ A, A.T @ W @ np.concatenate(rhs))
    return x.reshape(N + 1, n)[1:]


def test_rts_equals_the_batch_least_squares_solution():
    for seed in range(3):
        system = linear_system(seed)
        f = closed_loop_filter(*system)
        dxs, Ps = rts(f["P"], f["P_prior"], f["Phi"], f["dx"])
        np.testing.assert_allclose(f["x"] - dxs, batch_wls(*system), atol=1e-9)
        # the smoothed covariance is at most the filtered one at every epoch (PSD difference)
        for P, P_s in zip(f["P"], Ps):
            assert np.linalg.eigvalsh(P - P_s).min() > -1e-12
        assert np.allclose(Ps[-1], f["P"][-1]) and np.all(dxs[-1] == 0)


def test_a_random_constant_is_smoothed_to_its_final_estimate():
    """No process noise and Phi = I: every epoch's smoothed state is the last filtered one."""
    Phi, _, P0, m0, Hs, Rs, zs = linear_system(4, q=0.0)
    f = closed_loop_filter(np.eye(3), np.zeros((3, 3)), P0, m0, Hs, Rs, zs)
    dxs, Ps = rts(f["P"], f["P_prior"], f["Phi"], f["dx"])
    np.testing.assert_allclose(f["x"] - dxs, np.broadcast_to(f["x"][-1], f["x"].shape), atol=1e-10)
    np.testing.assert_allclose(Ps, np.broadcast_to(f["P"][-1], Ps.shape), atol=1e-12)
