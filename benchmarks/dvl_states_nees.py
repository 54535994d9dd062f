"""The DVL states' consistency over more simulated missions than the suite can afford: the
missions of ``tests/test_dvl_states.py`` (every DVL state from its prior, the clock 0.7 s behind,
the simulator's IMU errors) for seeds 0..S-1, both test missions and D realisations of the beams'
noise each, the first the test's own (numpy's SeedSequence reads the test's [7, s, n] and
draw 0's [7, s, n, 0] as one seed). Prints each state's NEES (``e^T P^-1 e`` of its block,
``tests.test_dvl_states.nees``; the misalignment's axes by their own variances), averaged over
the missions, beside its two-sided 95% chi-square band; the spread of the missions' NEES beside
chi-square's (twice its dof), and the mean of each block of 24 missions (the size of half the test's
set) beside the band of 24.

    .venv/bin/python -m benchmarks.dvl_states_nees [--seeds 24] [--draws 2] [--noise 0.02]
    (from the repository root; ``--noise 0.001``: a high-grade DVL, ``HIGH_GRADE_NOISE``;
    ``--seeds 60 --draws 1``: 120 missions on the test's own noise, the test's 48 the first)

About 1.2 s a mission on one core (96 missions: ~2 min).
"""

from __future__ import annotations

import argparse

import numpy as np

from dvlprob.nav.states import DVL_VECTOR
from tests.test_dvl_states import BEAM_NOISE, MISSIONS, dvl_block, nees, run
from tests.test_ekf import nees_band

#: The misalignment's axes on their own: their columns in ``draw_truth``'s order.
AXES = {"  roll": 1, "  pitch": 2, "  yaw": 3}
#: Missions per block whose mean is shown beside the band of that many.
BLOCK = 24


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=24)
    p.add_argument("--draws", type=int, default=2)
    p.add_argument("--noise", type=float, default=BEAM_NOISE, help="the beams' noise std [m/s]")
    args = p.parse_args()
    blocks, z = {name: [] for name in DVL_VECTOR}, []
    for seed in range(args.seeds):
        for number in MISSIONS:
            for draw in range(args.draws):
                _, truth, _, res, _ = run(seed, number, draw=draw, noise=args.noise)
                for name in DVL_VECTOR:
                    blocks[name].append(nees(res, truth, name))
                z.append((res.dvl[-1] - truth) / np.sqrt(np.diag(res.P[-1])[dvl_block(res)]))
    z, n = np.array(z), len(z)
    print(f"{n} missions: seeds 0-{args.seeds - 1}, missions {MISSIONS}, {args.draws} noise draws each "
          f"of {args.noise} m/s (the first the test's own)")
    rows = [(name, DVL_VECTOR[name].stop - DVL_VECTOR[name].start, np.array(values))
            for name, values in blocks.items()]
    rows += [(name, 1, z[:, col] ** 2) for name, col in AXES.items()]
    for name, size, values in rows:
        lo, hi = nees_band(size, n)
        means = [values[i:i + BLOCK].mean() for i in range(0, n - BLOCK + 1, BLOCK)]
        blo, bhi = nees_band(size, BLOCK)
        print(f"{name:14s} NEES {values.mean():5.2f}  band [{lo:.2f}, {hi:.2f}]  "
              f"{'inside ' if lo < values.mean() < hi else 'OUTSIDE'}  spread {values.var():5.2f} "
              f"(chi2 {2 * size})  per {BLOCK}: {' '.join(f'{m:.2f}' for m in means)} [{blo:.2f}, {bhi:.2f}]")


if __name__ == "__main__":
    main()
