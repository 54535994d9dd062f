"""The random streams of a run, one per source of randomness, so that no two share draws.

A stream is a numpy generator seeded by ``[tag, seed, trajectory]``: each source's draws are the
same whatever else a run does (the beam noise is the same with and without missing beams, the
aids are the same for every estimator), and a new source never moves an old one's draws. The
simulator seeds its missions with ``[seed, mission]`` (``dvlprob.data.sim``); two-element seeds
never meet the three-element ones here.
"""

from __future__ import annotations

import numpy as np

#: The tags: eq. (eqn:7)'s beam noise, the missing beams, the aiding sensors of a scored run and
#: those of the self-supervised labels' filter (``dvlprob.labels``).
BEAM_NOISE, MISSING_BEAMS, AIDING, LABEL_AIDING = 1, 2, 3, 4


def stream(tag: int, seed: int, trajectory: int) -> np.random.Generator:
    """The generator of source ``tag`` for run seed ``seed`` on trajectory ``trajectory``."""
    return np.random.default_rng([tag, seed, trajectory])
