"""Kernel terms kept only where they carry over to a trajectory the model was not trained on.

BIC (``gp.select_terms``) asks whether a term explains the training residuals. Labels whose own
error is correlated in time (GT's, or what is left of a lever arm and a clock offset in turns) give
a term something to explain on every trajectory that does not carry over to the next: on A-KIT's
GT labels an RBF term over the velocity, its vertical lengthscale 6 cm/s, raises the likelihood
by 181 nats (the BIC threshold 18), predicts the beams of a held-out training trajectory 4% better,
and still costs the filter on trajectories 12 and 13 (docs/results.md). What a filter cannot
average away is the slow part of the horizontal velocity error, so that is the criterion here:

    J(terms) = mean over pings of |W_30 (P e_held-out)|^2                                (1)

e_held-out (n, t) is each ping's beam residual predicted by the GP conditioned on every other
training trajectory (the trained hyperparameters; the exact leave-one-group-out formula
e_g = [K^-1]_gg^-1 [K^-1 r]_g, Rasmussen & Williams 2006, sec. 5.4.2, per group g), P the
horizontal rows of the beams' least-squares inverse (T^T T)^-1 T^T, and W_30 the moving average
over ``LOWFREQ_PINGS`` pings within a trajectory (``metrics.lowfreq_rmse``'s 30 s). The linear mean
is refitted in each fold: its weights enter K as a broad prior, ``MEAN_PRIOR_VARIANCE`` H H^T,
per beam (the shared weights of eq. (eqn:7) would couple the beams into one system four times
the size; the criterion compares terms, not means). Backward elimination: the term whose removal
lowers J most goes while J does not rise, then the rest are tested again.
"""

from __future__ import annotations

import logging

import numpy as np
import torch

from dvlprob.estimators.mogpr.cache import KernelSpec, cross_kernel

log = logging.getLogger(__name__)

#: The moving average of (1), in pings: ``metrics.LOWFREQ_WINDOW_S`` (30 s) at the DVL's 1 Hz
#: (A-KIT's and the simulator's ``data.dvl_rate_hz``), before any ``subsample``.
LOWFREQ_PINGS = 30
#: Prior variance of the linear mean's weights in the held-out fits, in standardised units, where
#: the weights are O(0.1): flat, so that each fold refits the mean from its own trajectories.
MEAN_PRIOR_VARIANCE = 100.0


def held_out_residuals(X: torch.Tensor, Y: torch.Tensor, noise: np.ndarray, spec: KernelSpec,
                       groups: np.ndarray) -> np.ndarray:
    """Each target's residual (n, t) under the GP of ``spec`` plus the broad linear-mean prior,
    conditioned on the other groups only (standardised units; NaN where Y is not observed).
    ``noise`` (t,) per output."""
    H = torch.cat([X, torch.ones(len(X), 1, dtype=X.dtype)], 1)
    K = (cross_kernel(spec, X, X) + MEAN_PRIOR_VARIANCE * H @ H.T).numpy()
    Yn = Y.numpy()
    out = np.full(Yn.shape, np.nan)
    for j in range(Yn.shape[1]):
        rows = np.flatnonzero(np.isfinite(Yn[:, j]))
        Kinv = np.linalg.inv(K[np.ix_(rows, rows)] + noise[j] * np.eye(len(rows)))
        alpha, g = Kinv @ Yn[rows, j], groups[rows]
        for group in np.unique(g):
            i = np.flatnonzero(g == group)
            out[rows[i], j] = np.linalg.solve(Kinv[np.ix_(i, i)], alpha[i])
    return out


def lowfreq_horizontal(residual: np.ndarray, P: np.ndarray, groups: np.ndarray, window: int) -> float:
    """(1): the mean square of the ``window``-ping moving average of ``P residual`` within each
    group, residual (n, t) [m/s], P (2, t); pings missing a beam left out. [(m/s)^2]"""
    v = residual @ P.T
    parts = []
    for group in np.unique(groups):
        e = v[groups == group]
        e = e[np.isfinite(e).all(1)]
        if len(e) >= window:
            parts.append(np.stack([np.convolve(a, np.ones(window) / window, mode="valid") for a in e.T], 1))
    return float(np.mean(np.concatenate(parts) ** 2)) if parts else float("nan")


def select_transferable(X: torch.Tensor, Y: torch.Tensor, noise: np.ndarray, spec: KernelSpec, kept: list[bool],
                        groups: np.ndarray, y_std: np.ndarray, P: np.ndarray, window: int) -> list[bool]:
    """Backward elimination of the ``kept`` terms of ``spec`` (all terms, in order) by (1), on the
    residual targets Y (n, t) of the linear mean in standardised units (``y_std`` (t,) to m/s),
    trajectories ``groups`` (n,). Returns the kept mask."""
    kept = list(kept)

    def J(mask: list[bool]) -> float:
        terms = [term for term, k in zip(spec, mask) if k]
        return lowfreq_horizontal(held_out_residuals(X, Y, noise, terms, groups) * y_std, P, groups, window)

    score = J(kept)
    while any(kept):
        without = {i: J([k and j != i for j, k in enumerate(kept)]) for i, k in enumerate(kept) if k}
        best = min(without, key=without.get)
        log.info("mogpr_sensor: held-out low-frequency horizontal error %.5f m/s with the kept terms, %.5f without "
                 "term %d", np.sqrt(score), np.sqrt(without[best]), best)
        if without[best] > score:
            break
        kept[best], score = False, without[best]
    return kept
