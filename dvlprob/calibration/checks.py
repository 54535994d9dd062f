"""``dvlprob check-data``: the per-trajectory consistency checks that say which trajectories to
trust: the recorded DVL against GT at the DVL, pure INS against GT, the IMU's rate against GT's;
and ``calibrate``'s warnings of a lever arm the data do not support.

    python -m dvlprob check-data data=akit       (every train and test trajectory)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dvlprob.calibration.calibrate import Calibration, cached_calibration
from dvlprob.data.trajectory import Trajectory
from dvlprob.dvl_report import dvl_report
from dvlprob.metrics import attitude_error
from dvlprob.nav.ins import dead_reckon
from dvlprob.rotations import euler_to_dcm, log_so3

#: check-data thresholds, from PROVENANCE.md's consistency table of A-KIT: the clean test
#: trajectories 12 and 13 have DVL-GT RMS <= 0.018 m/s (y), INS yaw drift <= 0.35 deg and gyro
#: mismatch <= 0.08 deg/s; the flagged ones are several times that.
MAX_DVL_GT_RMS = 0.05  # m/s, worst axis, after the lever arm (2.5x the clean trajectories')
MAX_INS_ATTITUDE_DRIFT_DEG = 2.0  # deg, worst axis over the trajectory (PROVENANCE: 0.02-0.35 clean)
MAX_RATE_RMS_DPS = 0.2  # deg/s, IMU gyro vs GT rate per interval, worst axis (PROVENANCE: <= 0.08 clean)



def check_trajectory(traj: Trajectory, lever_arm: np.ndarray, imu: bool = True) -> dict[str, object]:
    """The consistency of one trajectory: DVL-vs-GT velocity RMS per axis, raw (GT at the
    stamps), with the lever arm, and with the lever arm at the DVL's measurement times (its clock
    offset, ``DVLData.time_offset``); with ``imu`` the IMU's checks (``imu_checks``; without, only
    the DVL's, all that GT labels need); and the failed checks (the DVL's on the last of its
    residuals; missing DVL samples left out, and counted)."""
    stamped = dataclasses.replace(traj, dvl=dataclasses.replace(traj.dvl, time_offset=0.0))
    raw = traj.dvl.v - traj.gt.at(traj.dvl.t).v_body
    lever = traj.dvl.v - stamped.gt_at_dvl(lever_arm, np.eye(3))
    after = traj.dvl.v - traj.gt_at_dvl(lever_arm, np.eye(3))
    result = {"time_offset_s": float(traj.dvl.time_offset), "dvl_gt_rms_raw": np.sqrt(np.nanmean(raw**2, 0)),
              "dvl_gt_rms_lever_arm": np.sqrt(np.nanmean(lever**2, 0)), "dvl_gt_rms_after": np.sqrt(np.nanmean(after**2, 0)),
              "invalid_dvl_samples": len(traj.invalid_dvl)}
    flags = []
    if traj.invalid_dvl:
        flags.append(f"{len(traj.invalid_dvl)} impossible DVL sample(s), missing pings (at {traj.invalid_dvl[0]:.1f} s"
                     f"{', ...' if len(traj.invalid_dvl) > 1 else ''})")
    if result["dvl_gt_rms_after"].max() > MAX_DVL_GT_RMS:
        flags.append(f"DVL-GT velocity RMS {result['dvl_gt_rms_after'].max():.3f} m/s > {MAX_DVL_GT_RMS}")
    if imu:
        result.update(imu_checks(traj))
        drift, rate_rms = result["ins_attitude_drift_deg"], result["imu_rate_rms_dps"]
        if drift.max() > MAX_INS_ATTITUDE_DRIFT_DEG:
            flags.append(f"pure-INS attitude drift {drift.max():.2f} deg > {MAX_INS_ATTITUDE_DRIFT_DEG}")
        if rate_rms.max() > MAX_RATE_RMS_DPS:
            flags.append(f"IMU-GT rate RMS {rate_rms.max():.3f} deg/s > {MAX_RATE_RMS_DPS}")
    result["flags"] = flags
    return result


def imu_checks(traj: Trajectory) -> dict[str, np.ndarray]:
    """The IMU against GT: the worst attitude error of pure INS from the GT start per axis [deg]
    and the RMS of the gyro (mean over each GT interval) against GT's body rate [deg/s]."""
    idx, ins = dead_reckon(traj.imu, traj.gt)
    drift = np.rad2deg(np.abs(attitude_error(np.array([s.C for s in ins]), euler_to_dcm(traj.gt.euler[idx])))).max(0)
    edges = np.searchsorted(traj.imu.t, traj.gt.t, side="right")  # IMU samples in (t_k, t_k+1]
    rate = np.stack([traj.imu.gyro[a:b].mean(0) if b > a else np.full(3, np.nan) for a, b in zip(edges[:-1], edges[1:])])
    C = euler_to_dcm(traj.gt.euler)
    gt_rate = log_so3(np.swapaxes(C[:-1], -1, -2) @ C[1:]) / np.diff(traj.gt.t)[:, None]  # over each interval
    return {"ins_attitude_drift_deg": drift, "imu_rate_rms_dps": np.rad2deg(np.sqrt(np.nanmean((rate - gt_rate) ** 2, 0)))}


@dataclass(frozen=True)
class ChecksLeverArm:
    """The lever arm the data checks use: the ``configured`` one (``dvl.lever_arm_m``) when it is
    set or GT's point is calibrated (``gt_at_imu``, ``data.installation=calibrated``: GT is then at
    the IMU's point and the DVL at its lever arm from there), else the one calibrated on the
    training trajectories (eq. (1); ``cache_dir``, the clock offsets fitted with ``fit_offsets``),
    so that a DVL mounted off GT's point is not flagged for the rotation its lever arm adds in turns."""

    configured: np.ndarray
    gt_at_imu: bool = False
    cache_dir: str | None = None
    fit_offsets: bool = False

    def of(self, train: list[Trajectory]) -> np.ndarray:
        """The lever arm (3,) [m] for the training trajectories ``train``."""
        if self.configured.any() or self.gt_at_imu:
            return self.configured
        return cached_calibration(self.cache_dir, train, self.fit_offsets).lever_arm


def dvl_check(traj: Trajectory, T: np.ndarray) -> dict:
    """The trajectory's DVL by itself (``dvl_report.dvl_report``, at the beam geometry T): what a
    mission without GT or an IMU can be checked by."""
    return dvl_report(traj.dvl.v, traj.dvl.beams, T, traj.dvl.covariance)


def dvl_table(reports: dict[str, dict]) -> str:
    """``dvl_check`` reports as a table, a row per trajectory ("-" where a report has no figure)."""
    def cells(r: dict, *path: str, fmt: str = ".3f") -> str:
        for key in path:
            r = r.get(key) if isinstance(r, dict) else None
        if r is None:
            return "-"
        return "/".join(format(x, fmt) for x in r) if isinstance(r, list) else format(r, fmt)

    w = max([6, *map(len, reports)])
    rows = [f"{'traj':>{w}} {'pings':>6} {'bad v':>5} {'bad beams':>11} {'tilt [deg]':>23} {'azimuth [deg]':>27} "
            f"{'LS-DVL rms x/y/z [m/s]':>22} {'noise [m/s]':>11} {'cov/noise x/y/z':>16}"]
    for n, r in reports.items():
        rows.append(f"{n:>{w}} {r['pings']:>6} {r['invalid_velocity']:>5} {'/'.join(map(str, r['invalid_beams'])):>11} "
                    f"{cells(r, 'geometry', 'tilt_deg', fmt='.2f'):>23} {cells(r, 'geometry', 'azimuth_deg', fmt='.1f'):>27} "
                    f"{cells(r, 'ls_vs_reported_mps', 'rms', fmt='.4f'):>22} {cells(r, 'beam_noise_mps', fmt='.4f'):>11} "
                    f"{cells(r, 'covariance', 'ratio', fmt='.2f'):>16}")
    return "\n".join(rows)


def check_table(results: dict[int, dict[str, object]]) -> str:
    """``check_trajectory`` results as a table, a row per trajectory."""
    rows = [f"{'traj':>5} {'d [s]':>6} {'dvl-gt raw x/y/z [m/s]':>22} {'lever arm':>20} {'lever arm, at t+d':>20} "
            f"{'INS drift r/p/y [deg]':>22} {'IMU-GT rate [deg/s]':>20}  flags"]
    for n, r in results.items():
        cells = [" ".join(f"{x:.3f}" for x in r[k]) for k in ("dvl_gt_rms_raw", "dvl_gt_rms_lever_arm", "dvl_gt_rms_after",
                                                                 "ins_attitude_drift_deg", "imu_rate_rms_dps")]
        rows.append(f"{n:>5} {r['time_offset_s']:6.3f} {cells[0]:>22} {cells[1]:>20} {cells[2]:>20} {cells[3]:>22} "
                    f"{cells[4]:>20}  {'; '.join(r['flags']) or 'ok'}")
    return "\n".join(rows)


def check_json(results: dict[int, dict[str, object]], lever_arm: np.ndarray) -> dict[str, object]:
    """``check_trajectory`` results as JSON: ``{"lever_arm_m": [..], "trajectories": {traj:
    {time_offset_s, dvl_gt_rms_raw, dvl_gt_rms_lever_arm, dvl_gt_rms_after, ins_attitude_drift_deg,
    imu_rate_rms_dps, flags, dvl}}}`` (vectors as x, y, z lists; ``dvl`` the DVL by itself, ``dvl_check``)."""
    return {"lever_arm_m": [float(x) for x in lever_arm],
            "trajectories": {str(n): {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in r.items()}
                             for n, r in results.items()}}


#: A lever arm calibrate warns of: a component whose standard error exceeds LEVER_ARM_STD_M (the
#: motion does not observe it: straight legs, no turn), or one longer than PLAUSIBLE_LEVER_ARM_M:
#: just beyond the largest offset found on the Snapir (GT's point 1.9 m ahead of the IMU,
#: docs/data.md); a longer one is a sign of something else, such as a clock offset held fixed
#: (0.7 s reads as 2.6 m of vertical lever arm on the simulator, issue 30).
LEVER_ARM_STD_M = 0.3
PLAUSIBLE_LEVER_ARM_M = 2.0


def lever_arm_warnings(calibration: Calibration) -> list[str]:
    """What the fitted lever arm's components say against ``LEVER_ARM_STD_M`` and
    ``PLAUSIBLE_LEVER_ARM_M``: one sentence per component out of bounds."""
    out = []
    for axis, value, se in zip("xyz", calibration.lever_arm, calibration.se[4:]):
        if se > LEVER_ARM_STD_M:
            out.append(f"lever arm {axis} = {value:+.2f} +- {se:.2f} m: the motion does not observe it (std > "
                       f"{LEVER_ARM_STD_M} m); set dvl.lever_arm_m from the installation drawing")
        elif abs(value) > PLAUSIBLE_LEVER_ARM_M:
            out.append(f"lever arm {axis} = {value:+.2f} +- {se:.2f} m: beyond {PLAUSIBLE_LEVER_ARM_M} m from the IMU, "
                       "more than a vehicle's geometry gives; a clock offset held fixed (--fix-time-offsets) or GT at "
                       "another point reads as one")
    return out
