"""The filter over one trajectory, and the smoother when asked: from GT at its first covered
epoch, through one DVL measurement model per ping (with the motion constraint below pings of
fewer than 3 beams), and the aiding sensors simulated from GT. Shared by the scored runs
(``dvlprob.run.scores``) and the self-supervised labels (``dvlprob.labels``). A process makes
each filter run once (``dvlprob.memo``)."""

from __future__ import annotations

import numpy as np

from dvlprob import memo
from dvlprob.config import EKFConfig
from dvlprob.data.trajectory import Trajectory
from dvlprob.nav import aiding
from dvlprob.nav.ekf import EKFResult, INSDVLFilter, Measurement, Solution
from dvlprob.nav.ins import NavState, first_epoch
from dvlprob.nav.measurements import DVLMeasurement, MotionConstraint, constrain
from dvlprob.nav.smoother import smooth
from dvlprob.rotations import euler_to_dcm
from dvlprob.timings import phase


def simulate_aiding(traj: Trajectory, cfg: EKFConfig, rng: np.random.Generator) -> list[list[Measurement]] | None:
    """The aiding of ``cfg.aiding`` at the trajectory's DVL epochs (when its samples measure),
    from GT with the noise of ``rng`` (``aiding.simulate``), or a mission without GT its own
    recorded depth and fixes (``aiding.recorded``); None without aiding."""
    if not cfg.aiding:
        return None
    if traj.gt is None:
        return aiding.recorded(traj, cfg)
    return aiding.simulate(traj.gt_at_pings, cfg, rng)


#: Seconds of IMU samples a static alignment averages (roll and pitch from the specific force,
#: Groves 2013, sec. 14.2.1): a vehicle at rest on deck or at the surface before a dive.
STATIC_ALIGNMENT_S = 10.0


def start_state(traj: Trajectory, start: list[float] | None = None, heading_deg: float | None = None,
                C_bd: np.ndarray | None = None) -> NavState:
    """Where the filter starts: GT's state at the first epoch the IMU covers, or for a mission
    without GT ``start_without_gt`` (``data.start``, ``data.start_heading_deg``, the DVL's C_b^d)."""
    if traj.gt is not None:
        return NavState.from_ground_truth(traj.gt, first_epoch(traj.imu, traj.gt))
    return start_without_gt(traj, start, heading_deg, C_bd)


def start_without_gt(traj: Trajectory, start: list[float] | None = None, heading_deg: float | None = None,
                     C_bd: np.ndarray | None = None) -> NavState:
    """A mission without GT starts at its first DVL epoch the IMU covers (as ``ins.first_epoch``
    for GT; sample 0 covers one interval before its stamp): at its first
    position fix (else ``start``, [lat_deg, lon_deg, alt_m], ``data.start``), at its depth there
    when it has a depth sensor, with the IMU's own attitude (else a static alignment over the first
    ``STATIC_ALIGNMENT_S``, heading ``heading_deg``, ``data.start_heading_deg``) and the velocity of
    the first DVL sample that has one, from the DVL frame (``C_bd``, C_b^d; default the body's) into
    NED (its lever-arm term, w x l, left out: the start's velocity std covers it). A ValueError
    names the key it lacks."""
    epochs = traj.dvl.epochs
    covered = np.flatnonzero(epochs >= traj.imu.t[0] - np.median(np.diff(traj.imu.t[:100])))
    if not covered.size:
        raise ValueError(f"trajectory {traj.number}: no DVL epoch inside the IMU's span")
    t0 = float(epochs[covered[0]])
    if traj.fixes is not None:
        pos = np.array([traj.fixes.lat[0], traj.fixes.lon[0], traj.fixes.alt[0]])
    elif start is not None:
        pos = np.array([np.deg2rad(start[0]), np.deg2rad(start[1]), float(start[2])])
    else:
        raise ValueError(f"trajectory {traj.number} has no GT and no position fix: give data.start=[lat_deg,lon_deg,alt_m]")
    if traj.depth is not None:
        pos[2] = -float(np.interp(t0, traj.depth.t, traj.depth.depth))
    k = min(int(np.searchsorted(traj.imu.t, t0)), len(traj.imu.t) - 1)
    if traj.imu.euler is not None:
        euler = traj.imu.euler[k]
    elif heading_deg is not None:
        f = traj.imu.acc[traj.imu.t <= traj.imu.t[0] + STATIC_ALIGNMENT_S].mean(0)  # f^b = -C_n^b g^n at rest
        euler = np.array([np.arctan2(-f[1], -f[2]), np.arctan2(f[0], np.hypot(f[1], f[2])), np.deg2rad(heading_deg)])
    else:
        raise ValueError(f"trajectory {traj.number}: its IMU gives no orientation; give data.start_heading_deg "
                         "(static alignment)")
    C = euler_to_dcm(euler)
    finite = covered[np.isfinite(traj.dvl.v[covered]).all(1)]
    v_body = traj.dvl.v[finite[0]] @ (np.eye(3) if C_bd is None else C_bd) if finite.size else np.zeros(3)
    return NavState(t0, pos, C @ v_body, C)


#: Bytes of solutions a process keeps (``navigate``): a 400 s trajectory's filter and smoother
#: hold ~10 MB (P, P before the update and Phi per epoch, and the smoothed P), so this keeps a
#: job's yardsticks and the labels of its training trajectories.
REMEMBERED_BYTES = 256 * 2**20
solutions = memo.Remembered(REMEMBERED_BYTES)


def navigate(traj: Trajectory, measurements: list[DVLMeasurement], cfg: EKFConfig,
             aids: list[list[Measurement]] | None = None, start: NavState | None = None
             ) -> tuple[EKFResult, Solution | None]:
    """``INSDVLFilter(cfg).run`` over the trajectory from ``start`` (default ``start_state``), with
    ``ekf.motion_constraint`` on pings whose DVL model has fewer than 3 beams and each epoch's
    aiding ``aids``; and its RTS-smoothed solution with ``ekf.smoother=rts`` (else None). A run
    this process made from the same inputs is not made again: a copy of it is returned."""
    return solutions.get((traj, measurements, cfg, aids, start), lambda: run_filter(traj, measurements, cfg, aids, start))


def run_filter(traj: Trajectory, measurements: list[DVLMeasurement], cfg: EKFConfig,
               aids: list[list[Measurement]] | None = None, start: NavState | None = None
               ) -> tuple[EKFResult, Solution | None]:
    """What ``navigate`` computes, every time."""
    if start is None:
        start = start_state(traj)
    if cfg.motion_constraint:
        constraint = MotionConstraint.from_statistics(cfg.constraint_std_mps, cfg.constraint_time_s,
                                                      float(np.median(np.diff(traj.dvl.t))))
        measurements = constrain(measurements, constraint)
    with phase("filter"):
        # not past GT, where nothing would judge the epoch (as ``Trajectory.with_dvl_time_offset``
        # drops a sample whose known offset puts it there): a clock-offset state moves the epochs
        res = INSDVLFilter(cfg).run(traj.imu, start, traj.dvl.epochs, measurements, aids,
                                    end=traj.gt.t[-1] if traj.gt is not None else None)
    if not len(res.t):
        raise ValueError(f"trajectory {traj.number}: no DVL epoch ({traj.dvl.epochs[0]:.1f}-{traj.dvl.epochs[-1]:.1f} s) "
                         f"lies inside the IMU's span ({traj.imu.t[0]:.1f}-{traj.imu.t[-1]:.1f} s): nothing to filter")
    with phase("smoother"):
        return res, smooth(res) if cfg.smoother == "rts" else None
