"""Time the INS/DVL EKF on one 400 s trajectory (40,000 IMU steps, ~400 DVL updates), with the
velocity update (loosely coupled) and the beam update (tightly coupled), side by side.

    .venv/bin/python benchmarks/ekf.py [--data PATH] [--repeats 5]

Uses A-KIT trajectory 12 when found (DVLPROB_DATA or ../shared/data/A-KIT), else a simulated
mission. Prints the median wall time over the timed runs (after one untimed warm-up run) and the
ratio to real time of each (goal: >= 1000x).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from dvlprob.config import EKFConfig, SimConfig
from dvlprob.data.akit import load_trajectory
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix, simulate_beams
from dvlprob.estimators import LeastSquares
from dvlprob.nav.ekf import INSDVLFilter
from dvlprob.nav.ins import NavState, first_epoch
from dvlprob.nav.measurements import DVLMount, beam_updates, velocity_updates

GOAL_REALTIME_RATIO = 1000.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=os.environ.get("DVLPROB_DATA", "../shared/data/A-KIT"))
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if (Path(args.data) / "Trajectory12").is_dir():
        traj, source = load_trajectory(args.data, 12), f"A-KIT trajectory 12 ({args.data})"
    else:
        traj, source = simulate_trajectory(12, SimConfig()), "simulated mission 12"
    beams = simulate_beams(traj.dvl.v, 0.011, 0.0, 0.02, np.random.default_rng(0))
    v, R = LeastSquares().predict(beams)
    mount = DVLMount()
    updates = {"velocity": velocity_updates(v, R, mount, beams),
               "beams": beam_updates(beams, np.full(beams.shape, 0.02**2), janus_matrix(), mount)}
    start = NavState.from_ground_truth(traj.gt, first_epoch(traj.imu, traj.gt))
    ekf = INSDVLFilter(EKFConfig())
    print(f"data: {source}")
    for name, measurements in updates.items():
        ekf.run(traj.imu, start, traj.dvl.t, measurements)  # untimed warm-up (first-touch memory, caches)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            result = ekf.run(traj.imu, start, traj.dvl.t, measurements)
            times.append(time.perf_counter() - t0)
        duration = result.t[-1] - start.t
        median = float(np.median(times))
        print(f"[{name} update] IMU steps: {np.sum((traj.imu.t > start.t) & (traj.imu.t <= result.t[-1]))}, "
              f"DVL updates: {result.counts['updated']}, beams used: {result.counts['beams_used']}, "
              f"trajectory: {duration:.1f} s; wall time median {median:.3f} s, min {min(times):.3f} s over "
              f"{args.repeats} runs; {duration / median:.0f}x real time (goal >= {GOAL_REALTIME_RATIO:.0f}x)")


if __name__ == "__main__":
    main()
