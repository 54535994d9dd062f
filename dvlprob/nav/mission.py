"""The filter over one trajectory, and the smoother when asked: from GT at its first covered
epoch, through one DVL measurement model per ping (with the motion constraint below pings of
fewer than 3 beams), and the aiding sensors simulated from GT. Shared by the scored runs
(``dvlprob.run.scores``) and the self-supervised labels (``dvlprob.labels``)."""

from __future__ import annotations

import numpy as np

from dvlprob.config import EKFConfig
from dvlprob.data.trajectory import Trajectory
from dvlprob.nav import aiding
from dvlprob.nav.ekf import EKFResult, INSDVLFilter, Measurement, Solution
from dvlprob.nav.ins import NavState, first_epoch
from dvlprob.nav.measurements import DVLMeasurement, MotionConstraint, constrain
from dvlprob.nav.smoother import smooth


def simulate_aiding(traj: Trajectory, cfg: EKFConfig, rng: np.random.Generator) -> list[list[Measurement]] | None:
    """The aiding of ``cfg.aiding`` at the trajectory's DVL epochs (when its samples measure),
    from GT with the noise of ``rng`` (``aiding.simulate``); None without aiding."""
    if not cfg.aiding:
        return None
    return aiding.simulate(traj.gt_at_pings, cfg, rng)


def navigate(traj: Trajectory, measurements: list[DVLMeasurement], cfg: EKFConfig,
             aids: list[list[Measurement]] | None = None) -> tuple[EKFResult, Solution | None]:
    """``INSDVLFilter(cfg).run`` over the trajectory from its GT state at the first epoch the
    IMU covers, with ``ekf.motion_constraint`` on pings whose DVL model has fewer than 3 beams
    and each epoch's aiding ``aids``; and its RTS-smoothed solution with ``ekf.smoother=rts``
    (else None)."""
    start = NavState.from_ground_truth(traj.gt, first_epoch(traj.imu, traj.gt))
    if cfg.motion_constraint:
        constraint = MotionConstraint.from_statistics(cfg.constraint_std_mps, cfg.constraint_time_s,
                                                      float(np.median(np.diff(traj.dvl.t))))
        measurements = constrain(measurements, constraint)
    res = INSDVLFilter(cfg).run(traj.imu, start, traj.dvl.epochs, measurements, aids)
    if not len(res.t):
        raise ValueError(f"trajectory {traj.number}: no DVL epoch ({traj.dvl.epochs[0]:.1f}-{traj.dvl.epochs[-1]:.1f} s) "
                         f"lies inside the IMU's span ({traj.imu.t[0]:.1f}-{traj.imu.t[-1]:.1f} s): nothing to filter")
    return res, smooth(res) if cfg.smoother == "rts" else None
