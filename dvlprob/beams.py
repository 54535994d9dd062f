"""The beams a run's estimators see: eq. (eqn:7) and the configured DVL error scenario on the
truth velocity of ``data.truth``, with the configured beams missing. The second step of
data -> beams -> estimator -> EKF -> metrics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dvlprob.core import DataError
from dvlprob.data.context import Context, build_context
from dvlprob.data.trajectory import Trajectory, VelocityTruth
from dvlprob.dvl import BeamError, MissingBeams
from dvlprob.random_streams import BEAM_NOISE, MISSING_BEAMS, stream


@dataclass(frozen=True)
class BeamSource:
    """Where a run's beams come from: eq. (eqn:7) with ``error`` on the ``truth`` velocity
    (``Trajectory.velocity``), or with ``recorded`` the DVL's own (its invalid beams NaN, no
    simulated error; ``root`` names the data in the error when a trajectory has none); either with
    the ``missing`` beams. Seeded by (``seed``, trajectory)."""

    truth: VelocityTruth
    error: BeamError
    missing: MissingBeams
    seed: int
    recorded: bool = False
    root: str = ""


def synthesize_beams(traj: Trajectory, source: BeamSource) -> tuple[np.ndarray, np.ndarray, Context]:
    """The beams of ``traj`` from ``source``, the missing ones NaN (their own stream, so the noise
    is the same with and without them). Returns beams (M, 4), the target velocity (M, 3) and the
    pings' context."""
    v = traj.velocity(source.truth)
    if source.recorded:
        if traj.dvl.beams is None:
            raise DataError(f"data.beams=recorded: trajectory {traj.label} of {source.root} records no beams (A-KIT's "
                            "DVL files do not; a log folder of import-log or export-log, or data=sim, does)")
        beams = traj.dvl.beams
    else:
        beams = source.error.simulate(v, stream(BEAM_NOISE, source.seed, traj.key))
    beams = source.missing.apply(beams, traj.dvl.t, stream(MISSING_BEAMS, source.seed, traj.key))
    return beams, v, build_context(traj, beams)
