"""MOGPR training and prediction speed at n = 4400 (A-KIT trajectories 1-11), side by side.

    .venv/bin/python benchmarks/mogpr_train.py [--plain-iterations 1] [--noise shared per_task]
    .venv/bin/python benchmarks/mogpr_train.py --optimizers [--lbfgs-iterations 100]

For each noise model it prints: plain gpytorch (exact, Cholesky on the 3n x 3n Kronecker
system) time per iteration, measured over ``--plain-iterations`` and scaled to 50; the fast
exact path's time for 50 iterations; their ratio; the bound, 50 x (one n x n Cholesky and one
inverse per distinct noise level), timed in the same run; and the fast path's ratio to it.
Then the per-ping predict latency (one beam vector, mean + covariance) and how far the cached
variance is from the exact one on trajectories 12 and 13.

``--optimizers``: the paper's MOGPR (per_task noise, fast exact path) trained by Adam (50
iterations, lr 0.1, the paper's fit) and by L-BFGS (the default: strong-Wolfe, to its convergence
criterion or ``--lbfgs-iterations``, from its start on every k-th ping), side by side:
factorisations (loss evaluations), seconds, final loss, whether L-BFGS converged, and the seconds
it took to reach Adam's final loss, its start included (goal: at most ``GOAL_LBFGS_TIME_RATIO``
of Adam's time).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import numpy as np
import torch

from dvlprob.config import SimConfig, TrainerConfig
from dvlprob.data.akit import load_trajectory
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import simulate_beams
from dvlprob.estimators import MOGPR

ITERATIONS = 50
GOAL_SPEEDUP, GOAL_BOUND_RATIO, GOAL_LATENCY_MS = 10.0, 2.0, 1.0
GOAL_LBFGS_TIME_RATIO = 0.5


def compare_optimizers(beams: np.ndarray, v: np.ndarray, lbfgs_iterations: int) -> None:
    """Adam (50) and L-BFGS (the default: to its criterion, from its start on a subset of the
    pings, ``gp.subset_start``) on the same data, from the same documented init."""
    fits = {}
    for name, trainer in (("adam", TrainerConfig(iterations=ITERATIONS)),
                          ("lbfgs", TrainerConfig(optimizer="lbfgs", iterations=lbfgs_iterations))):
        model = MOGPR(trainer=trainer)
        model.fit(beams, v)
        fits[name] = model.history
        rec = model.history.record()
        print(f"{name:>6}: {rec['factorisations']} factorisations, {rec['iterations']} iterations, "
              f"{rec['seconds']:.1f} s, final loss {rec['loss']:.6f}, converged {rec['converged']}", flush=True)
        if rec["start"]:
            start = rec["start"]
            print(f"        of which the start on every {start['every']}th ping: {start['factorisations']} factorisations "
                  f"of n = {len(beams) // start['every']}, {start['seconds']:.1f} s, loss {start['loss']:.6f}, "
                  f"converged {start['converged']}", flush=True)
    adam, lbfgs = fits["adam"], fits["lbfgs"]
    start_s = lbfgs.start["seconds"] if lbfgs.start else 0.0
    per_eval = (lbfgs.seconds - start_s) / lbfgs.evaluations
    reached = next((k + 1 for k, x in enumerate(lbfgs.loss) if x <= adam.loss[-1]), None)
    if reached is None:
        print(f"L-BFGS did not reach Adam's loss {adam.loss[-1]:.6f} in {lbfgs.evaluations} evaluations")
    else:
        seconds = start_s + reached * per_eval
        print(f"L-BFGS reached Adam's final loss after its start and {reached} evaluations on all pings, {seconds:.1f} s: "
              f"{seconds / adam.seconds:.2f}x Adam's time (goal <= {GOAL_LBFGS_TIME_RATIO}); converged in "
              f"{lbfgs.seconds / adam.seconds:.2f}x")
    print(f"L-BFGS final loss - Adam's: {min(lbfgs.loss) - adam.loss[-1]:+.6f} (per target; x {3 * len(beams)} "
          f"targets = {(min(lbfgs.loss) - adam.loss[-1]) * 3 * len(beams):+.1f} nats)")


def pings(root: str, numbers) -> tuple[np.ndarray, np.ndarray]:
    if (Path(root) / "Trajectory1").is_dir():
        trajs = [load_trajectory(root, n) for n in numbers]
    else:
        trajs = [simulate_trajectory(n, SimConfig()) for n in numbers]
    beams = [simulate_beams(t.dvl.v, 0.011, 0.0, 0.02, np.random.default_rng([1, 0, t.number])) for t in trajs]
    return np.concatenate(beams), np.concatenate([t.dvl.v for t in trajs])


def bound_seconds(n: int, levels: int, repeats: int = 3) -> float:
    """50 x (Cholesky + inverse) per distinct noise level, best of ``repeats``."""
    A = torch.randn(n, n, dtype=torch.float64)
    S = A @ A.T / n + torch.eye(n, dtype=torch.float64)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        L = torch.linalg.cholesky(S)
        torch.cholesky_inverse(L)
        best = min(best, time.perf_counter() - t0)
    return ITERATIONS * levels * best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=os.environ.get("DVLPROB_DATA", "../shared/data/A-KIT"))
    parser.add_argument("--plain-iterations", type=int, default=1)
    parser.add_argument("--noise", nargs="+", default=["shared", "per_task"])
    parser.add_argument("--optimizers", action="store_true", help="Adam against L-BFGS (and nothing else)")
    parser.add_argument("--lbfgs-iterations", type=int, default=100)
    args = parser.parse_args()
    beams, v = pings(args.data, range(1, 12))
    if args.optimizers:
        print(f"n = {len(beams)} training pings, float64, {torch.get_num_threads()} threads")
        compare_optimizers(beams, v, args.lbfgs_iterations)
        return
    test_beams, _ = pings(args.data, [12, 13])
    n = len(beams)
    print(f"n = {n} training pings, float64, {torch.get_num_threads()} threads")
    for noise in args.noise:
        levels = 1 if noise == "shared" else 3
        plain = MOGPR(noise=noise, engine="gpytorch", trainer=TrainerConfig(iterations=args.plain_iterations))
        t0 = time.perf_counter()
        plain.fit(beams, v)
        plain_50 = plain.history.seconds / args.plain_iterations * ITERATIONS
        fast = MOGPR(noise=noise, trainer=TrainerConfig(iterations=ITERATIONS))
        fast.fit(beams, v)
        bound = bound_seconds(n, levels)
        print(f"[{noise}] plain gpytorch: {plain.history.seconds / args.plain_iterations:.1f} s/iteration "
              f"-> {plain_50:.0f} s for {ITERATIONS} (measured over {args.plain_iterations})")
        print(f"[{noise}] fast exact: {fast.history.seconds:.1f} s for {ITERATIONS} iterations "
              f"({fast.history.seconds / ITERATIONS:.2f} s/iteration); speed-up {plain_50 / fast.history.seconds:.1f}x "
              f"(goal >= {GOAL_SPEEDUP:.0f}x)")
        print(f"[{noise}] bound: {bound:.1f} s ({levels} x Cholesky + inverse per iteration); "
              f"fast / bound = {fast.history.seconds / bound:.2f} (goal <= {GOAL_BOUND_RATIO:.0f})")
        print(f"[{noise}] final loss: fast {fast.history.loss[-1]:.4f}, plain after {args.plain_iterations}: "
              f"{plain.history.loss[-1]:.4f}")
        del plain
    # per-ping latency and cache accuracy, on the last fast model
    exact = MOGPR(**vars(dataclasses.replace(fast.cfg, cache_rank=0)))
    exact.load_state_dict(fast.state_dict())
    times = []
    for b in test_beams[:300]:
        t0 = time.perf_counter()
        fast.predict(b[None])
        times.append(time.perf_counter() - t0)
    var_cached = np.diagonal(fast.predict(test_beams)[1], axis1=1, axis2=2)
    var_exact = np.diagonal(exact.predict(test_beams)[1], axis1=1, axis2=2)
    rel = var_cached / var_exact - 1
    t0 = time.perf_counter()
    exact.predict(test_beams[:1])
    print(f"per-ping predict (rank {fast.cfg.cache_rank} cache): median {1e3 * np.median(times):.3f} ms, "
          f"p95 {1e3 * np.percentile(times, 95):.3f} ms (goal median < {GOAL_LATENCY_MS} ms); "
          f"exact variance for one ping: {1e3 * (time.perf_counter() - t0):.1f} ms")
    print(f"cached vs exact predictive variance on {len(test_beams)} test pings: median {np.median(rel):.2e}, "
          f"max {rel.max():.2e}, min {rel.min():.2e} (relative)")


if __name__ == "__main__":
    main()
