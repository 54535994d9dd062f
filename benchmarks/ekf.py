"""Time the INS/DVL EKF on one 400 s trajectory (40,000 IMU steps, ~400 DVL updates), side by side:
the 12-state filter with the velocity update and with the beam update, the 23-state filter (DVL
scale factor, misalignment and beam biases, position, with depth and position-fix aiding) and
the 23-state filter followed by the RTS smoother.

    .venv/bin/python benchmarks/ekf.py [--data PATH] [--repeats 5]

Uses A-KIT trajectory 12 when found (DVLPROB_DATA or ../shared/data/A-KIT), else a simulated
mission. Prints the median wall time over the timed runs (after one untimed warm-up run each),
the ratio to real time of each (goal: >= 1000x for the 12-state filter) and each one's speed
as a fraction of the 12-state beam-update filter's, measured in the same run (goal: the 23-state
filter plus smoother at >= 0.5x).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

from dvlprob.build import filter_setup
from dvlprob.config import AIDS, DVL_STATES, EKFConfig, SimConfig
from dvlprob.data.akit import load_trajectory
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix, simulate_beams
from dvlprob.estimators import LeastSquares
from dvlprob.nav import aiding
from dvlprob.nav.ins import NavState, first_epoch
from dvlprob.nav.measurements import DVLMount, beam_updates, velocity_updates
from dvlprob.nav.smoother import smooth

GOAL_REALTIME_RATIO = 1000.0
#: The 23-state filter with smoother at >= this fraction of the 12-state filter's speed (issue 17).
GOAL_FULL_SPEED_RATIO = 0.5


def median_time(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    fn()  # untimed warm-up (first-touch memory, caches)
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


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
    beam_meas = beam_updates(beams, np.full(beams.shape, 0.02**2), janus_matrix(), mount)
    start = NavState.from_ground_truth(traj.gt, first_epoch(traj.imu, traj.gt))
    full = dataclasses.replace(EKFConfig(), dvl_states=list(DVL_STATES), aiding=list(AIDS), update="beams")
    aids = aiding.simulate(traj.gt_at_pings, filter_setup(full).aiding, np.random.default_rng(0))
    ekf12, ekf23 = filter_setup(EKFConfig()).filter(), filter_setup(full).filter()
    cases = {
        "12 states, velocity update": lambda: ekf12.run(traj.imu, start, traj.dvl.t, velocity_updates(v, R, mount, beams)),
        "12 states, beam update": lambda: ekf12.run(traj.imu, start, traj.dvl.t, beam_meas),
        f"{ekf23.layout.n} states, beam update, depth + fixes": lambda: ekf23.run(traj.imu, start, traj.dvl.t, beam_meas, aids),
        f"{ekf23.layout.n} states + RTS smoother": lambda: smooth(ekf23.run(traj.imu, start, traj.dvl.t, beam_meas, aids)),
    }
    print(f"data: {source}")
    timed = {name: median_time(fn, args.repeats) for name, fn in cases.items()}
    reference = timed["12 states, beam update"][0]
    for name, (median, result) in timed.items():
        duration = result.t[-1] - start.t
        print(f"[{name}] trajectory {duration:.1f} s; wall time median {median:.3f} s over {args.repeats} runs; "
              f"{duration / median:.0f}x real time; speed {reference / median:.2f} x the 12-state beam-update filter's")
    print(f"goals: >= {GOAL_REALTIME_RATIO:.0f}x real time (12 states), 23 states + smoother >= "
          f"{GOAL_FULL_SPEED_RATIO} x the 12-state filter's speed")


if __name__ == "__main__":
    main()
