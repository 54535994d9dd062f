"""The beams a run's estimators see: eq. (eqn:7) and the configured DVL error scenario on the
truth velocity of ``data.truth``, with the configured beams missing. The second step of
data -> beams -> estimator -> EKF -> metrics."""

from __future__ import annotations

import numpy as np

from dvlprob.config import Config
from dvlprob.core import DataError
from dvlprob.data.context import Context, build_context
from dvlprob.data.trajectory import Trajectory
from dvlprob.dvl import beam_matrix, drop_beams, error_scenario, simulate_beams
from dvlprob.random_streams import BEAM_NOISE, MISSING_BEAMS, stream


def synthesize_beams(traj: Trajectory, cfg: Config) -> tuple[np.ndarray, np.ndarray, Context]:
    """Beams of eq. (eqn:7) and the DVL error scenario (``dvl.error``) from the configured truth
    velocity, seeded by (seed, trajectory), or with ``data.beams=recorded`` the DVL's own (its
    invalid beams NaN, no simulated error); with the configured beams missing (NaN; their own
    stream, so the noise is the same with and without them). Returns beams (M, 4), the target
    velocity (M, 3) and the pings' context."""
    v = traj.velocity(cfg.data.truth)
    if cfg.data.beams == "recorded":
        if traj.dvl.beams is None:
            raise DataError(f"data.beams=recorded: trajectory {traj.number} of {cfg.data.root} records no beams (A-KIT's "
                            "DVL files do not; a log folder of import-log or export-log, or data=sim, does)")
        beams = drop_beams(traj.dvl.beams, traj.dvl.t, cfg.dvl.missing_beam_prob, cfg.dvl.dead_beams, cfg.dvl.outages,
                           stream(MISSING_BEAMS, cfg.seed, traj.number))
        return beams, v, build_context(traj, beams)
    beams = simulate_beams(v, cfg.dvl.bias, cfg.dvl.scale_factor, cfg.dvl.noise_std,
                           stream(BEAM_NOISE, cfg.seed, traj.number), beam_matrix(cfg.dvl.beam_pitch_deg, cfg.dvl.beam_unit_vectors),
                           **error_scenario(cfg.dvl))
    beams = drop_beams(beams, traj.dvl.t, cfg.dvl.missing_beam_prob, cfg.dvl.dead_beams, cfg.dvl.outages,
                       stream(MISSING_BEAMS, cfg.seed, traj.number))
    return beams, v, build_context(traj, beams)
