"""The estimator in the navigator's loop: one DVL sample's beams to the filter's measurement model,
as the batch run makes them for a whole trajectory (``dvlprob.run.scores.measurements_for``), but
one ping at a time and in order, each call timed (its latency).

A trained estimator predicts per ping from what it holds (the GP sensor model from its cached
prediction strategy, in eval mode, no refit). What the batch run takes from the trajectory, the
ping keeps itself: the beams of the pings before it (``Context.beam_window``) and, for the
beam update, the last velocity the estimator gave (``MOGPRSensor.beams_at``)."""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from dvlprob.data.context import BEAM_HISTORY, Context
from dvlprob.dvl import MIN_BEAMS
from dvlprob.estimators import Estimator
from dvlprob.nav.measurements import (BeamUpdate, Constrained, DVLMeasurement, DVLMount, MotionConstraint,
                                      VelocityUpdate)


class EstimatorPings:
    """``estimator`` (trained) per ping: with ``update="velocity"`` its velocity and covariance
    (``VelocityUpdate``), with ``"beams"`` its corrected beams along the rows of ``T``
    (``BeamUpdate``; an estimator without ``predict_beams`` gives the velocity update), the motion
    constraint below a ping of fewer than 3 beams when given. ``latency_s`` holds each call's
    time [s]."""

    def __init__(self, estimator: Estimator, mount: DVLMount, update: str, T: np.ndarray,
                 constraint: MotionConstraint | None = None):
        if estimator.needs_imu_window:
            raise ValueError(f"{estimator.name}: reads the IMU window before each ping, which the navigator's "
                             "per-ping model does not give (BeamsNet version v1); use version v2")
        self.estimator, self.mount, self.T, self.constraint = estimator, mount, T, constraint
        self.beams_update = update == "beams" and hasattr(estimator, "predict_beams")
        self.history: deque[np.ndarray] = deque(maxlen=BEAM_HISTORY + 1)
        self.held = np.full(3, np.nan)  # the last finite velocity (the beam update's v_hat)
        self.latency_s: list[float] = []

    def __call__(self, beams: np.ndarray, velocity: np.ndarray | None = None,
                 covariance: np.ndarray | None = None) -> DVLMeasurement:
        """The measurement model of one ping's beams (4,) [m/s] (NaN: not received); the DVL's own
        velocity and covariance are not used."""
        start = time.perf_counter()
        beams = np.asarray(beams, dtype=float)
        while len(self.history) < BEAM_HISTORY:  # the first pings repeat ping 0 (``build_context``)
            self.history.append(beams)
        self.history.append(beams)
        context = Context(np.stack(self.history)[None], np.zeros((1, 1, 6)), np.zeros(1))
        m = self.measurement(beams[None], context)
        if self.constraint is not None and (not m.usable() or m.beams < MIN_BEAMS):
            m = Constrained(m, self.constraint)
        self.latency_s.append(time.perf_counter() - start)
        return m

    def measurement(self, beams: np.ndarray, context: Context) -> VelocityUpdate | BeamUpdate:
        """One ping's (1, 4) model, unconstrained."""
        v, cov = self.estimator.predict(beams, context)
        if np.isfinite(v[0]).all():
            self.held = v[0]
        if not self.beams_update:
            return VelocityUpdate(v[0], cov[0], self.mount, int(np.isfinite(beams[0]).sum()))
        if hasattr(self.estimator, "beams_at"):
            corrected, variance = self.estimator.beams_at(beams, self.held[None])
        else:
            corrected, variance = self.estimator.predict_beams(beams, context)
        T = self.T if self.estimator.beam_matrix is None else self.estimator.beam_matrix
        return BeamUpdate.received(corrected[0], variance[0], T, self.mount)

    def state_dict(self) -> dict:
        """What the next ping depends on: the beam history and the held velocity."""
        return {"history": [b.copy() for b in self.history], "held": self.held.copy()}

    def load_state_dict(self, state: dict) -> None:
        self.history = deque((b.copy() for b in state["history"]), maxlen=BEAM_HISTORY + 1)
        self.held = state["held"].copy()


def latency_ms(model_s: list[float], epochs: list[tuple[int, float]]) -> dict[str, float] | None:
    """Per-ping latency [ms], p50, p99 and max: for each epoch (its ping, the seconds of the push
    that stepped it) the estimator's call on its ping (``EstimatorPings.latency_s``) and that push."""
    if not epochs:
        return None
    ms = 1e3 * np.array([model_s[ping] + step for ping, step in epochs])
    return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)), "max": float(ms.max())}
