"""The random streams of a run, one per source of randomness, so that no two share draws.

A stream is a numpy generator seeded by ``[tag, seed, mission]``: each source's draws are the
same whatever else a run does (the beam noise is the same with and without missing beams, the
aids are the same for every estimator), and a new source never moves an old one's draws. The
mission is its key (``Trajectory.key``): an integer name stands for itself, so A-KIT's trajectory
12 and a log's mission named ``12`` draw the same, whatever number the log gave it on import; any
other name is seeded by ``[tag, seed, NAMED, its digest]``. The simulator seeds its missions with
``[seed, mission]`` (``dvlprob.data.sim``); two-element seeds never meet the longer ones here.
"""

from __future__ import annotations

import hashlib

import numpy as np

#: The tags: eq. (eqn:7)'s beam noise, the missing beams, the aiding sensors of a scored run and
#: those of the self-supervised labels' filter (``dvlprob.labels``).
BEAM_NOISE, MISSING_BEAMS, AIDING, LABEL_AIDING = 1, 2, 3, 4
#: The element that marks a named (not integer) mission's seed, before its digest.
NAMED = 0


def name_digest(name: str) -> int:
    """The first 8 bytes of a name's UTF-8 SHA-256 as an integer below 2**64: the same in every
    process, platform and import order."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")


def mission_entropy(mission: int | str) -> list[int]:
    """The seed elements of a mission key: ``[n]`` for an integer, ``[NAMED, name_digest]`` for a name."""
    if isinstance(mission, (int, np.integer)):
        return [int(mission)]
    return [NAMED, name_digest(str(mission))]


def mission_id(mission: int | str) -> int:
    """A mission key as one int64 (``Context.trajectory``, where pings are grouped by mission): an
    integer key itself, a name a negative number from its digest (never an integer key's)."""
    if isinstance(mission, (int, np.integer)):
        return int(mission)
    return -1 - name_digest(str(mission)) % 2**62


def stream(tag: int, seed: int, mission: int | str) -> np.random.Generator:
    """The generator of source ``tag`` for run seed ``seed`` on the mission keyed ``mission``."""
    return np.random.default_rng([tag, seed, *mission_entropy(mission)])
