"""One test trajectory's result: the estimator per ping, through the EKF (and the smoother), and
the yardsticks beside it: the calibrated-LS oracle and the perfect-aiding floor."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dvlprob.beams import BeamSource, synthesize_beams
from dvlprob.calibration.calibrate import recorded_dvl_error
from dvlprob.calibration.checks import check_trajectory
from dvlprob.calibration.correction import VelocityCorrection, fit_correction
from dvlprob.data.context import Context
from dvlprob.data.trajectory import Trajectory, VelocityTruth
from dvlprob.estimators import Estimator
from dvlprob.estimators.oracle import OracleLS
from dvlprob.labels import Labeller, gt_labels, select
from dvlprob.metrics import (attitude_error, coverage_2sigma, coverage_by_speed, dead_reckoning_error_final,
                             horizontal_error_final, horizontal_error_rmse, navigation_rmse, nees, velocity_error_stats,
                             velocity_rmse)
from dvlprob.nav.ekf import Measurement
from dvlprob.nav.results import EKFResult, Solution
from dvlprob.nav.ins import dead_reckon
from dvlprob.nav.measurements import DVLMeasurement, DVLMount, beam_updates, velocity_updates
from dvlprob.nav.mission import FilterSetup, Start, navigate, simulate_aiding
from dvlprob.nav.states import DVL_VECTOR
from dvlprob.rotations import dcm_to_euler, euler_to_dcm, log_so3
from dvlprob.random_streams import AIDING, stream
from dvlprob.timings import phase

log = logging.getLogger(__name__)
#: R std of perfect aiding [m/s]: the EKF fed the target velocity itself (issue 8; the
#: perfect-aiding column of A-KIT's PROVENANCE.md uses the same value).
FLOOR_R_STD = 0.01
#: Why a run on the DVL's own beams has no oracle row (the table's line).
NO_ORACLE = ("no oracle: the beams are the DVL's own (data.beams=recorded), whose true error is unknown, so there is "
             "no error to remove")
#: The scores of a navigation solution that a smoothed one and the floor keep, and those the
#: oracle's filter keeps.
SOLUTION_SCORES = ("ekf_rmse", "position_rmse_m", "position_error_final_m")
ORACLE_SCORES = (*SOLUTION_SCORES, "nis_mean", "smoothed")


@dataclass(frozen=True)
class Scoring:
    """What a run scores its test trajectories with (``dvlprob.build.scoring`` makes it from the
    config): the ``beams`` and the DVL's ``mount`` and beam geometry ``T``; the run's filter
    ``setup`` and the yardsticks' (``yardstick``: no DVL state), whether the filter runs at all
    (``navigate``, ``ekf.enabled``) and its ``update`` (``ekf.update``: velocity or beams);
    the reference of the per-ping scores (``reference_gt``, ``data.reference=gt``); the lever arm the
    data checks flag a trajectory with (``checks_lever_arm``, ``dvl.lever_arm_m``); the ``labels``
    whose GT-label selection the corrected-DVL floor is fitted on; the ``start`` of a mission
    without GT; the simulated DVL's true clock offset [s] (``true_time_offset_s``, known to the
    oracle and the floor; ``simulated``: whether there is a simulator's truth); the ``seed`` of the
    simulated aiding."""

    beams: BeamSource
    mount: DVLMount
    T: np.ndarray
    setup: FilterSetup
    yardstick: FilterSetup
    labels: Labeller
    checks_lever_arm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    navigate: bool = True
    update: str = "velocity"
    reference_gt: bool = False
    start: Start = Start()
    true_time_offset_s: float = 0.0
    simulated: bool = False
    seed: int = 0


@dataclass
class Scored:
    """One test trajectory scored: its ``result`` (metrics.json's entry), the estimator's velocity
    ``v_hat`` (M, 3) and covariance per ping ``cov`` (M, 3, 3) (the R trace) with the ``reference``
    it is judged against (M, 3), and its filter's and smoother's solutions (None where not run)."""

    result: dict[str, Any]
    v_hat: np.ndarray
    cov: np.ndarray
    reference: np.ndarray
    filtered: EKFResult | None = None
    smoothed: Solution | None = None


def reference_velocity(traj: Trajectory, v: np.ndarray, scoring: Scoring) -> np.ndarray:
    """What per-ping scores judge against (``data.reference``): the target velocity v (M, 3) of
    ``data.truth`` (``dvl``), or GT at the DVL when each sample measures (``gt``,
    ``labels.gt_labels``). ``(M, 3)`` [m/s]."""
    return gt_labels(traj, scoring.mount) if scoring.reference_gt else v


def corrected_dvl(train: list[Trajectory], scoring: Scoring) -> VelocityCorrection:
    """The recorded DVL's linear correction (``dvlprob.calibration.correction``, ``linear``) fitted against GT
    at the DVL on the training trajectories whose DVL agrees with GT (``labels.select`` for GT
    labels): the DVL of the corrected-DVL floor."""
    used, _ = select(train, scoring.labels, source="gt")
    return fit_correction([t.dvl.v for t in used], [gt_labels(t, scoring.mount) for t in used], "linear")


def score_trajectory(traj: Trajectory, estimator: Estimator, scoring: Scoring,
                     correction: VelocityCorrection | None = None) -> Scored:
    """The trajectory's beams through the trained ``estimator``: the per-ping scores against the
    reference velocity (``reference_velocity``), the data checks' flag count, the EKF (and
    smoother, ``ekf.smoother``) with the configured update and aiding against GT, its DVL states,
    pure INS, then the oracle and the floor on the same beams and aiding (and with ``correction``
    the floor aided by the DVL it corrects, ``corrected_dvl``)."""
    beams, v, context = synthesize_beams(traj, scoring.beams)
    if not np.isfinite(beams).any():
        raise ValueError(f"test trajectory {traj.label}: no ping holds a beam (dvl.outages, dvl.missing_beam_prob, "
                         "dvl.dead_beams, or every DVL sample missing): nothing to score")
    with phase("predict"):
        v_hat, cov = estimator.predict(beams, context)
    reference = reference_velocity(traj, v, scoring)
    result = score_velocity(traj, v_hat, cov, reference)
    flags = check_trajectory(traj, scoring.checks_lever_arm)["flags"]
    if flags:
        log.warning("test trajectory %s fails the data checks (dvlprob check-data): %s", traj.key, "; ".join(flags))
    result["data_check_flags"] = len(flags)
    setup = scoring.setup
    aids = simulate_aiding(traj, setup, stream(AIDING, scoring.seed, traj.key))
    scored = Scored(result, v_hat, cov, reference)
    if scoring.navigate:
        with phase("predict"):
            measurements = measurements_for(estimator, beams, context, v_hat, cov, scoring)
        scored.filtered, scored.smoothed = navigate(traj, measurements, setup, aids)
        with phase("ins"):
            pure_ins = ins_rmse(traj)
        result.update(filter_scores(traj, scored.filtered, scored.smoothed), ins_rmse=pure_ins)
        if any(name in setup.layout for name in DVL_VECTOR):
            result["dvl_calibration"] = dvl_calibration(scored.filtered, traj, scoring)
    if scoring.true_time_offset_s:  # the oracle and the floor know the DVL's clock
        told = traj.with_dvl_time_offset(scoring.true_time_offset_s)
        same = np.isin(traj.dvl.t, told.dvl.t)
        beams, v, reference, context = beams[same], v[same], reference[same], context[same]
        aids = simulate_aiding(told, setup, stream(AIDING, scoring.seed, traj.key))
        traj = told
    result.update(references(traj, beams, context, v, reference, scoring, aids, correction))
    return scored


#: Why a mission without GT has no scores (metrics.json's ``reason``).
NO_GT = "a mission without GT: navigated, not scored (every score needs GT)"


def navigate_mission(traj: Trajectory, estimator: Estimator, scoring: Scoring) -> Scored:
    """A test mission without GT: its beams through the trained ``estimator`` and the EKF (and
    smoother) with the log's own depth and fixes as aiding, from ``nav.mission.start_without_gt``
    (``scoring.start``: ``data.start``, ``data.start_heading_deg``). Its ``result`` has no score, the reason, the
    final position and its std where the filter has position states, and the mean NIS."""
    beams, v, context = synthesize_beams(traj, scoring.beams)
    with phase("predict"):
        v_hat, cov = estimator.predict(beams, context)
        measurements = measurements_for(estimator, beams, context, v_hat, cov, scoring)
    aids = simulate_aiding(traj, scoring.setup, stream(AIDING, scoring.seed, traj.key))
    filtered, smoothed = navigate(traj, measurements, scoring.setup, aids, scoring.start.state(traj))
    final = smoothed if smoothed is not None else filtered
    result: dict[str, Any] = {"scored": False, "reason": NO_GT, "pings": int(len(traj.dvl.t)),
                              "final_position": {"lat_deg": float(np.rad2deg(final.pos[-1, 0])),
                                                 "lon_deg": float(np.rad2deg(final.pos[-1, 1])),
                                                 "alt_m": float(final.pos[-1, 2])},
                              "nis_mean": float(np.nanmean(filtered.nis)) if np.isfinite(filtered.nis).any() else None}
    if "p" in filtered.layout:
        p = filtered.layout["p"].start
        result["final_position_std_m"] = [float(np.sqrt(final.P[-1, p + i, p + i])) for i in range(3)]
    return Scored(result, v_hat, cov, np.full_like(v_hat, np.nan), filtered, smoothed)


def measurements_for(estimator: Estimator, beams: np.ndarray, context: Context, v_hat: np.ndarray, cov: np.ndarray,
                     scoring: Scoring) -> list[DVLMeasurement]:
    """The EKF's measurement per ping for ``scoring.update``: the estimator's velocity and
    covariance (``velocity``), or its corrected beams and their variances (``beams``; an estimator
    without ``predict_beams`` is used through the velocity update, with a warning)."""
    mount = scoring.mount
    if scoring.update == "beams" and hasattr(estimator, "predict_beams"):
        corrected, variance = estimator.predict_beams(beams, context)
        T = scoring.T if estimator.beam_matrix is None else estimator.beam_matrix
        return beam_updates(corrected, variance, T, mount)
    if scoring.update == "beams":
        log.warning("ekf.update=beams: %s has no beam-level output; it is used through the velocity update",
                    estimator.name)
    return velocity_updates(v_hat, cov, mount, beams)


def score_velocity(traj: Trajectory, v_hat: np.ndarray, cov: np.ndarray, v: np.ndarray) -> dict[str, Any]:
    """Per-ping scores of an estimate (M, 3) with covariance (M, 3, 3) against the target v (M, 3):
    RMSE, 2-sigma coverage (also per third of the speed range), what a filter keeps of the error
    (mean, low-frequency RMSE, lag-1 autocorrelation) and the final error of DVL-only dead
    reckoning with the GT attitude."""
    return {"velocity_rmse": velocity_rmse(v_hat, v), "coverage_2sigma": coverage_2sigma(v_hat, v, cov),
            "coverage_2sigma_by_speed": coverage_by_speed(v_hat, v, cov),
            "velocity_error": velocity_error_stats(v_hat, v, traj.dvl.t),
            "dr_position_error_final_m": dead_reckoning_error_final(v_hat, traj.gt_at_pings)}


def navigation_scores(traj: Trajectory, sol: Solution) -> dict[str, Any]:
    """A navigation solution against GT at its epochs (interpolated between GT's own): the RMSE of
    velocity and attitude, the horizontal position RMSE over the run and the final error (a
    single noisy sample)."""
    gt, pos = traj.gt.at(sol.t), sol.pos
    position, percent = horizontal_error_final(pos[:, 0], pos[:, 1], gt.lat, gt.lon, gt.alt)
    return {"ekf_rmse": navigation_rmse(sol.v_ned, sol.euler, gt.v_ned, gt.euler),
            "position_rmse_m": horizontal_error_rmse(pos[:, 0], pos[:, 1], gt.lat, gt.lon, gt.alt),
            "position_error_final_m": position, "position_error_final_percent": percent}


def filter_scores(traj: Trajectory, res: EKFResult, smoothed: Solution | None = None) -> dict[str, Any]:
    """A forward run against GT: RMSEs, position RMSE and final error, NEES, the mean NIS of the
    DVL updates scaled to 3 degrees of freedom (``3 sum NIS / sum dof``: 3 for a consistent
    filter), what happened to each measurement, and the scores of its ``smoothed`` solution when
    given (``smoothed``: ekf_rmse, position_rmse_m, position_error_final_m)."""
    gt = traj.gt.at(res.t)
    err = np.concatenate([res.v_ned - gt.v_ned, attitude_error(res.C, euler_to_dcm(gt.euler))], axis=1)
    V, PSI = res.layout["v"], res.layout["psi"]
    used = np.isin(res.status, ("updated", "partial"))
    scores = {
        **navigation_scores(traj, res),
        "nees_velocity": float(nees(err[:, :3], res.P[:, V, V]).mean()),
        "nees_attitude": float(nees(err[:, 3:], res.P[:, PSI, PSI]).mean()),
        "nis_mean": float(3.0 * res.nis[used].sum() / res.dof[used].sum()) if used.any() else float("nan"),
        "ekf_measurements": res.counts,
    }
    if smoothed is not None:
        scores["smoothed"] = {k: v for k, v in navigation_scores(traj, smoothed).items() if k in SOLUTION_SCORES}
    return scores


def dvl_calibration(res: EKFResult, traj: Trajectory, scoring: Scoring) -> dict[str, dict[str, Any]]:
    """The DVL states' final estimates and std beside the truth of the run's beams: eq. (eqn:7)'s
    configured error and, when the beams come from the recorded DVL velocity (``data.truth`` dvl or smoothed),
    that velocity's own error against GT (``calibrate.recorded_dvl_error``), both parts recorded.
    Beams of eq. (eqn:7) from v_dvl = (1 + s_r)(I - [phi_r x]) u read (1 + s)(I - [phi x]) u + b with
    s = (1 + s_c)(1 + s_r) - 1, phi = phi_c + phi_r (phi_c: the true mounting of ``dvl.true_mounting_deg``
    against the configured one, to first order), b = b_c. Vectors are keyed by axis or beam number.
    The truth is that of the raw beams: an estimator that corrects them leaves its own residual.
    ``time_offset``: the DVL clock offset in all [s], the epochs' own plus the state's, with the
    simulated DVL's true one as the truth where there is one (``dvl.true_time_offset_s``)."""
    L, P, final = res.layout, res.P[-1], res.dvl[-1]
    recorded = {}
    if VelocityTruth(scoring.beams.truth) is not VelocityTruth.gt:
        mount = scoring.mount
        recorded = recorded_dvl_error(traj, mount.lever_arm, mount.C_bd, list(L.names))
    error = scoring.beams.error
    s_c, b_c = error.scale, np.broadcast_to(np.asarray(error.bias, dtype=float), (4,))
    phi_c = log_so3(error.C_rel.T)  # C_rel = exp(-[phi x]) ~ I - [phi x]
    # the estimate (position in the DVL vector), the configured and recorded truth, a unit, keys
    parts = {"scale_factor": (slice(0, 1), np.array([s_c]), recorded.get("scale_factor", np.zeros(1)), 1.0, ["value"]),
             "misalignment": (slice(1, 4), phi_c, recorded.get("misalignment", np.zeros(3)), np.rad2deg(1.0),
                              ["roll", "pitch", "yaw"]),
             "beam_bias": (slice(4, 8), b_c, np.zeros(4), 1.0, ["1", "2", "3", "4"])}
    out = {}
    for name, (pos, configured, rec, unit, keys) in parts.items():
        if name not in L:
            continue
        truth = {"scale_factor": (1 + s_c) * (1 + rec) - 1, "misalignment": configured + rec,
                 "beam_bias": configured}[name]
        values = {"value": final[pos] * unit, "std": np.sqrt(np.diag(P)[L[name]]) * unit, "truth": truth * unit,
                  "truth_configured": configured * unit, "truth_recorded_dvl": rec * unit}
        label = "misalignment_deg" if name == "misalignment" else name
        out[label] = {k: float(v[0]) if len(keys) == 1 else dict(zip(keys, map(float, v))) for k, v in values.items()}
    if "time_offset" in L:
        tau = L["time_offset"]
        out["time_offset"] = {"value": traj.dvl.time_offset + float(final[DVL_VECTOR["time_offset"]][0]),
                              "std": float(np.sqrt(P[tau, tau][0, 0])), "epochs": traj.dvl.time_offset,
                              **({"truth": scoring.true_time_offset_s} if scoring.simulated else {})}
    return out


def ins_rmse(traj: Trajectory) -> dict[str, float]:
    """Pure INS dead reckoning from the same GT start, scored like the EKF: the ceiling."""
    ins_idx, ins = dead_reckon(traj.imu, traj.gt)
    return navigation_rmse(np.array([s.v for s in ins]), dcm_to_euler(np.array([s.C for s in ins])),
                           traj.gt.v_ned[ins_idx], traj.gt.euler[ins_idx])


def references(traj: Trajectory, beams: np.ndarray, context: Context, v: np.ndarray, reference: np.ndarray,
               scoring: Scoring, aids: list[Measurement] | None = None,
               correction: VelocityCorrection | None = None) -> dict[str, Any]:
    """The yardsticks every estimator is shown beside: the calibrated-LS ``oracle`` (the
    simulated beam error removed, honest R) per ping against ``reference`` and through the EKF
    with the run's update type and aiding, and the perfect-aiding ``floor`` (the EKF fed the
    target velocity v with R = FLOOR_R_STD^2 I, the same aiding); with ``correction``, also the
    ``floor_corrected`` (the same, v corrected by it). They know the DVL's errors (the floor: those
    of its velocity), so their filter estimates no DVL state. On the DVL's own beams
    (``data.beams=recorded``) the beams' true error is unknown: there is no oracle (``NO_ORACLE``)."""
    out: dict[str, Any] = {}
    ekf = scoring.yardstick
    if not scoring.beams.recorded:
        with phase("oracle", absorb=True):
            oracle_model = OracleLS(scoring.beams.error)
            oracle_v, oracle_cov = oracle_model.predict(beams)
            out["oracle"] = oracle = score_velocity(traj, oracle_v, oracle_cov, reference)
            if scoring.navigate:
                res, smoothed = navigate(traj, measurements_for(oracle_model, beams, context, oracle_v, oracle_cov,
                                                                scoring), ekf, aids)
                nav = filter_scores(traj, res, smoothed)
                oracle.update({k: nav[k] for k in ORACLE_SCORES if k in nav})
    out["floor"] = {}
    if not scoring.navigate:
        return out
    with phase("floor", absorb=True):
        floors = {"floor": v, **({"floor_corrected": correction.correct(v)} if correction is not None else {})}
        floor_R = np.broadcast_to(FLOOR_R_STD**2 * np.eye(3), (len(v), 3, 3))
        for name, aiding in floors.items():
            res, smoothed = navigate(traj, velocity_updates(aiding, floor_R, scoring.mount), ekf, aids)
            nav = filter_scores(traj, res, smoothed)
            out[name] = {k: nav[k] for k in SOLUTION_SCORES}
    return out
