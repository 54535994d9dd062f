"""MOGPRSensor at n = 4400 (A-KIT trajectories 1-11, bias 0.011, noise 0.02), side by side with
the paper's MOGPR: training time, per-ping predict latency, batch predict time, and how far the
cached covariance is from the exact one.

    .venv/bin/python benchmarks/mogpr_sensor.py [--ranks 64 256] [--noise shared]

Prints, for one run: MOGPR (paper settings, per_task) and MOGPRSensor training times and their
ratio; the sensor's per-ping latency (one beam vector -> velocity + covariance, median and p95
over 300 pings) at each cache rank and exact; the relative difference of the cached covariance
trace from the exact one on trajectories 12 and 13.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np
import torch

from mogpr_train import pings  # the same A-KIT pings (beside this script)
from dvlprob.estimators import MOGPR, MOGPRSensor

GOAL_LATENCY_MS = 1.0


def latency_ms(est, beams: np.ndarray) -> tuple[float, float]:
    times = []
    for b in beams:
        t0 = time.perf_counter()
        est.predict(b[None])
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), 1e3 * float(np.percentile(times, 95))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=os.environ.get("DVLPROB_DATA", "../shared/data/A-KIT"))
    parser.add_argument("--ranks", nargs="+", type=int, default=[64, 256])
    parser.add_argument("--noise", default="shared")
    parser.add_argument("--skip-mogpr", action="store_true", help="do not train the paper's MOGPR beside it")
    args = parser.parse_args()
    beams, v = pings(args.data, range(1, 12))
    test_beams, _ = pings(args.data, [12, 13])
    print(f"n = {len(beams)} training pings, float64, {torch.get_num_threads()} threads")
    sensor = MOGPRSensor(noise=args.noise, cache_rank=0).fit(beams, v)
    print(f"MOGPRSensor ({args.noise} noise, 50 iterations): {sensor.history.seconds:.1f} s training")
    if not args.skip_mogpr:
        mogpr = MOGPR().fit(beams, v)
        print(f"MOGPR (paper settings, per_task noise, 50 iterations): {mogpr.history.seconds:.1f} s training; "
              f"sensor / MOGPR = {sensor.history.seconds / mogpr.history.seconds:.2f}")
        median, p95 = latency_ms(mogpr, test_beams[:300])
        print(f"MOGPR per-ping predict (rank {mogpr.cfg.cache_rank} cache): median {median:.3f} ms, p95 {p95:.3f} ms")
    _, exact_cov = sensor.predict(test_beams)
    t0 = time.perf_counter()
    sensor.predict(test_beams[:1])
    print(f"MOGPRSensor exact covariance, one ping: {1e3 * (time.perf_counter() - t0):.1f} ms")
    for rank in args.ranks:
        cached = MOGPRSensor(**vars(dataclasses.replace(sensor.cfg, cache_rank=rank)))
        cached.load_state_dict(sensor.state_dict())
        median, p95 = latency_ms(cached, test_beams[:300])
        t0 = time.perf_counter()
        _, cov = cached.predict(test_beams)
        batch = time.perf_counter() - t0
        rel = np.trace(cov, axis1=1, axis2=2) / np.trace(exact_cov, axis1=1, axis2=2) - 1
        print(f"MOGPRSensor per-ping predict (rank {rank} cache): median {median:.3f} ms, p95 {p95:.3f} ms "
              f"(goal < {GOAL_LATENCY_MS} ms); {len(test_beams)} pings in one call: {batch:.2f} s; "
              f"covariance trace vs exact: median {np.median(rel):.2e}, max {rel.max():.2e}")


if __name__ == "__main__":
    main()
