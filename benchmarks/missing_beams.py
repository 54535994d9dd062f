"""Exact MOGPRSensor training with beams missing from the training pings, side by side.

    .venv/bin/python benchmarks/missing_beams.py [--missing 0 0.05 0.1 0.2 0.25 0.3]

The sensor model's targets are the beam residuals of A-KIT trajectories 1-11 (n = 4400; the
simulator without the data), with each beam missing from a ping at the rate given. With one
noise level for the four beams (``noise=shared``, the sensor's default) an iteration of the
fast exact NLL either factorises each beam on its own pings (``fast.Direct``, 4 Cholesky and
inverses) or factorises all pings once and downdates per beam (``fast.Downdated``, one Cholesky
and inverse, and a matrix product per beam); ``fast.downdate_is_cheaper`` picks one by flop
count. For each rate it prints both, timed in the same run (forward and backward of the
factorisations, best of 3), which one is picked, the NLL and gradient agreement, and one full
NLL iteration (kernel terms included) on the path picked.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np
import torch

from mogpr_train import pings  # the same A-KIT pings as the other benchmarks (beside this script)
from dvlprob.dvl import janus_matrix
from dvlprob.estimators.mogpr import fast

KINDS = ("rbf", "matern32", "rq")
NOISE = 0.05  # standardised noise variance, about the trained sensor's (0.02 m/s over a 0.09 m/s spread)
REPEATS = 3


def hyperparameters() -> list[torch.Tensor]:
    """Unit lengthscales and outputscales 0.5 (alpha 1 for RQ), in ``fast.ExactNLL``'s order."""
    out = []
    for kind in KINDS:
        out += [torch.ones(1, 3, dtype=torch.float64), torch.tensor(0.5, dtype=torch.float64)]
        out += [torch.ones(1, dtype=torch.float64)] if kind == "rq" else []
    return out


def timed(factorise, K: torch.Tensor, ws: fast.Workspace) -> tuple[float, float, torch.Tensor]:
    """Best time of factorising K and the backward pass (W and the noise gradient); the NLL
    and W."""
    best = math.inf
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        factors = factorise(K)
        W = torch.zeros_like(K)
        for f in factors:
            f.backward(W, ws("A"))
        best = min(best, time.perf_counter() - t0)
    return best, sum(f.nll for f in factors), W


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=os.environ.get("DVLPROB_DATA", "../shared/data/A-KIT"))
    parser.add_argument("--missing", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.2, 0.25, 0.3])
    args = parser.parse_args()
    beams, v = pings(args.data, range(1, 12))
    X = torch.as_tensor((v - v.mean(0)) / v.std(0))
    residual = beams - v @ janus_matrix().T
    R0 = torch.as_tensor((residual - residual.mean(0)) / residual.std(0))
    n, t = R0.shape
    print(f"n = {n} training pings, {t} beams, float64, {torch.get_num_threads()} threads")
    print("missing | Direct [s] | Downdated [s] | Direct / Downdated | picked | NLL rel. diff | W max rel. diff | "
          "one full iteration, picked path [s]")
    for p in args.missing:
        R = R0.clone()
        R[torch.as_tensor(np.random.default_rng(0).random(R.shape) < p)] = math.nan
        ws = fast.Workspace(n)
        K = ws("K").zero_()
        fast.add_terms(X, X, KINDS, ws, hyperparameters(), K)
        K = K.clone()  # the factorisations below reuse the workspace's buffers
        direct = timed(lambda K: [fast.Direct(K, cols, NOISE, idx, ws, j)
                                  for j, cols, idx in fast.observed_groups(R, True)], K, ws)
        downdated = timed(lambda K: [fast.Downdated(K, R, NOISE, ws)], K, ws) if p > 0 else direct
        picked = "Downdated" if fast.downdate_is_cheaper(R) else "Direct"
        nll_diff = abs(direct[1] - downdated[1]) / abs(direct[1])
        w_diff = float((direct[2] - downdated[2]).abs().max() / direct[2].abs().max())
        hyper = [h.requires_grad_() for h in hyperparameters()]
        noise = torch.full((t,), NOISE, dtype=torch.float64, requires_grad=True)
        t0 = time.perf_counter()
        fast.ExactNLL.apply(X, R, noise, True, KINDS, ws, *hyper).backward()
        full = time.perf_counter() - t0
        print(f"{p:7.2f} | {direct[0]:10.2f} | {downdated[0]:13.2f} | {direct[0] / downdated[0]:18.2f} | {picked:>9} | "
              f"{nll_diff:13.1e} | {w_diff:15.1e} | {full:.2f}")


if __name__ == "__main__":
    main()
