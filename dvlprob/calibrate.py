"""DVL installation calibration from trajectories with GT: lever arm, mounting and scale factor
by linear least squares; the recorded DVL's own error in the filter's terms; the statistics of
the EKF's motion constraint.

The DVL measures its own point's velocity in its frame (``dvlprob.dvl.velocity_at_dvl``),
``v_d = (1 + s) C_b^d (v^b + w x l)``. With C_b^d = I - [delta x] for a small mounting
rotation delta and first order in (s, delta, l):

    v_d - v^b = s v^b + [v^b x] delta + [w x] l                                        (1)

linear in theta = (s, delta, l), 7 unknowns, 3 equations per GT epoch, with v^b = C_n^b v^n
and the body rate w from consecutive GT attitudes (the reference, not the rebuilt IMU).
Standard errors are ``sqrt(diag(sigma^2 (A^T A)^-1))`` with sigma^2 from the residuals; the
residuals are correlated in time, so they are lower bounds.

    python -m dvlprob calibrate data=akit        (training trajectories of the data config)
    python -m dvlprob check-data data=akit       (every train and test trajectory)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dvlprob.data.trajectory import GroundTruth, Trajectory
from dvlprob.dvl import velocity_at_dvl
from dvlprob.rotations import euler_to_dcm, log_so3, skew

PARAMETERS = ("scale", "mount_roll_deg", "mount_pitch_deg", "mount_yaw_deg", "lever_x_m", "lever_y_m", "lever_z_m")


def gt_body_rate(gt: GroundTruth) -> np.ndarray:
    """Body rate w_nb^b at the GT epochs (M, 3) [rad/s] from consecutive attitudes: central
    differences ``log(C_{k-1}^T C_{k+1}) / (t_{k+1} - t_{k-1})``, one-sided at the ends."""
    C = euler_to_dcm(gt.euler)
    lo = np.concatenate([[0], np.arange(len(C) - 2), [len(C) - 2]])
    hi = np.concatenate([[1], np.arange(2, len(C)), [len(C) - 1]])
    return log_so3(np.swapaxes(C[lo], -1, -2) @ C[hi]) / (gt.t[hi] - gt.t[lo])[:, None]


def gt_at_dvl(traj: Trajectory, lever_arm, C_bd: np.ndarray) -> np.ndarray:
    """What a perfect DVL at ``lever_arm`` turned by ``C_bd`` would read at the GT epochs:
    ``C_b^d (v^b + w x l)`` of GT (``dvlprob.dvl.velocity_at_dvl``), ``(M, 3)`` [m/s]."""
    return velocity_at_dvl(traj.gt.v_body, gt_body_rate(traj.gt), lever_arm, C_bd)


def design(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (1) for one trajectory: A (3M, 7), y (3M,)."""
    v_b, w = traj.gt.v_body, gt_body_rate(traj.gt)
    A = np.concatenate([v_b[:, :, None], skew(v_b), skew(w)], axis=2)  # (M, 3, 7)
    return A.reshape(-1, len(PARAMETERS)), (traj.dvl.v - v_b).reshape(-1)


@dataclass
class Calibration:
    """theta (7,) and its standard errors (7,) in PARAMETERS order (angles in deg), and the RMS
    of ``v_d - v^b`` per axis before and after eq. (1)."""

    theta: np.ndarray
    se: np.ndarray
    rms_before: np.ndarray
    rms_after: np.ndarray

    @property
    def lever_arm(self) -> np.ndarray:
        return self.theta[4:]

    def table(self) -> str:
        rows = [f"{'parameter':>16} {'estimate':>10} {'std err':>9}"]
        rows += [f"{p:>16} {x:10.4f} {e:9.4f}" for p, x, e in zip(PARAMETERS, self.theta, self.se)]
        rows.append(f"residual RMS x/y/z [m/s]: before {' '.join(f'{r:.4f}' for r in self.rms_before)}, "
                    f"after {' '.join(f'{r:.4f}' for r in self.rms_after)}")
        return "\n".join(rows)


def calibrate(trajectories: list[Trajectory]) -> Calibration:
    """Least squares of eq. (1) over the given trajectories."""
    parts = [design(t) for t in trajectories]
    A, y = np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts])
    theta, *_ = np.linalg.lstsq(A, y, rcond=None)
    r = y - A @ theta
    sigma2 = r @ r / (len(y) - len(theta))
    se = np.sqrt(np.diag(sigma2 * np.linalg.inv(A.T @ A)))
    to_deg = np.r_[1.0, np.full(3, np.rad2deg(1.0)), np.ones(3)]
    return Calibration(theta * to_deg, se * to_deg, np.sqrt(np.mean(y.reshape(-1, 3) ** 2, 0)),
                       np.sqrt(np.mean(r.reshape(-1, 3) ** 2, 0)))


def recorded_dvl_error(traj: Trajectory, lever_arm: np.ndarray, C_bd: np.ndarray, states: list[str]
                       ) -> dict[str, np.ndarray]:
    """The recorded DVL velocity's own error against GT, in the EKF's DVL error model
    (``dvlprob.nav.measurements``, eq. (1)): ``v_dvl - u = s u + [u x] phi`` with
    ``u = C_b^d (v^b + w x l)`` from GT under the configured lever arm and mounting, fitted by
    least squares through the origin over the trajectory, for the blocks of ``states`` among
    ``scale_factor`` and ``misalignment`` (``{name: (1,) or (3,) [rad]}``). A velocity says
    nothing of beam biases, so they are not fitted."""
    u = gt_at_dvl(traj, lever_arm, C_bd)
    columns = {"scale_factor": u[:, :, None], "misalignment": skew(u)}
    fitted = [k for k in columns if k in states]
    if not fitted:
        return {}
    A = np.concatenate([columns[k] for k in fitted], axis=2).reshape(3 * len(u), -1)
    theta, *_ = np.linalg.lstsq(A, (traj.dvl.v - u).reshape(-1), rcond=None)
    sizes = np.cumsum([0] + [columns[k].shape[2] for k in fitted])
    return {k: theta[a:b] for k, a, b in zip(fitted, sizes, sizes[1:])}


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
