"""What the EKF's motion constraint assumes of the vehicle's motion (``ekf.constraint_std_mps``,
``ekf.constraint_time_s``, ``dvlprob.nav.measurements.MotionConstraint``), from GT: the body
velocity's lateral and vertical RMS and correlation time."""

from __future__ import annotations

import numpy as np

from dvlprob.data.trajectory import Trajectory


def correlation_time(series: list[np.ndarray], dt: float) -> float:
    """Correlation time [s] of a zero-mean process from trajectories of it (each (M,)): the
    integral of the pooled autocorrelation ``E[x_t x_t+k] / E[x^2]`` up to its first zero
    (trapezoidal, so lag 0 counts half)."""
    longest = max(len(x) for x in series)
    lag_sum, count = np.zeros(longest), np.zeros(longest)
    for x in series:
        full = np.correlate(x, x, mode="full")[len(x) - 1:]
        lag_sum[:len(x)] += full
        count[:len(x)] += np.arange(len(x), 0, -1)
    rho = lag_sum / np.maximum(count, 1) / (lag_sum[0] / count[0])
    zero = np.flatnonzero(rho <= 0.0)
    end = zero[0] if zero.size else longest
    return float((rho[:end].sum() - 0.5) * dt)


def motion_statistics(trajectories: list[Trajectory]) -> tuple[np.ndarray, np.ndarray]:
    """What the EKF's motion constraint assumes (``ekf.constraint_std_mps``, ``ekf.constraint_time_s``):
    the RMS [m/s] and correlation time [s] of the GT body velocity's lateral (y) and vertical
    (z) components, pooled over the trajectories. ``(2,), (2,)``."""
    v = [t.gt.v_body[:, 1:] for t in trajectories]
    dt = float(np.median(np.concatenate([np.diff(t.gt.t) for t in trajectories])))
    rms = np.sqrt(np.mean(np.concatenate(v) ** 2, 0))
    return rms, np.array([correlation_time([x[:, j] for x in v], dt) for j in range(2)])
