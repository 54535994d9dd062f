"""One job: trajectories -> synthetic beams -> estimator -> EKF -> metrics -> metrics.json and MLflow."""

from __future__ import annotations

import copy
import dataclasses
import fcntl
import json
import logging
import os
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pandas as pd

from dvlprob import figures, labels, tracking
from dvlprob.calibrate import check, log_so3, recorded_dvl_error
from dvlprob.config import Config, EKFConfig, VelocityTruth, validate
from dvlprob.data import Trajectory, load_split, resolve_root
from dvlprob.data.context import Context, build_context
from dvlprob.dvl import drop_beams, error_scenario, janus_matrix, simulate_beams
from dvlprob.estimators import Estimator, build_estimator, training_version
from dvlprob.estimators.gauss_markov import GaussMarkovR
from dvlprob.estimators.oracle import CalibratedLS
from dvlprob.metrics import (NAV_KEYS, attitude_error, coverage_2sigma, coverage_by_speed,
                             dead_reckoning_error_final, horizontal_error_final, horizontal_error_rmse, navigation_rmse,
                             nees, velocity_error_stats, velocity_rmse)
from dvlprob.nav.ekf import EKFResult, Measurement, Solution
from dvlprob.nav.measurements import DVLMount, beam_updates, velocity_updates
from dvlprob.nav.ins import dead_reckon
from dvlprob.nav.mission import forward, gt_epochs, simulate_aiding
from dvlprob.nav.smoother import smooth
from dvlprob.nav.states import LABELS, StateLayout
from dvlprob.rotations import dcm_to_euler, euler_to_dcm, wrap_angle

log = logging.getLogger(__name__)
#: Random-stream tags of the beam noise, the missing beams and the aiding sensors, so that they
#: never share a stream with each other or with the simulator's.
BEAM_NOISE_STREAM, MISSING_BEAM_STREAM, AIDING_STREAM = 1, 2, 3
#: R std of perfect aiding [m/s]: the EKF fed the target velocity itself (issue 8; the
#: perfect-aiding column of A-KIT's PROVENANCE.md uses the same value).
FLOOR_R_STD = 0.01


def synthesize_beams(traj: Trajectory, cfg: Config) -> tuple[np.ndarray, np.ndarray, Context]:
    """Beams of eq. (eqn:7) and the DVL error scenario (``dvl.error``) from the configured truth
    velocity, seeded by (seed, trajectory), with the configured beams missing (NaN; their own
    stream, so the noise is the same with and without them). Returns beams (M, 4), the target
    velocity (M, 3) and the pings' context."""
    v = traj.velocity(cfg.data.truth)
    rng = np.random.default_rng([BEAM_NOISE_STREAM, cfg.seed, traj.number])
    beams = simulate_beams(v, cfg.dvl.bias, cfg.dvl.scale_factor, cfg.dvl.noise_std, rng,
                           janus_matrix(cfg.dvl.beam_pitch_deg), **error_scenario(cfg.dvl))
    beams = drop_beams(beams, traj.dvl.t, cfg.dvl.missing_beam_prob, cfg.dvl.dead_beams, cfg.dvl.outages,
                       np.random.default_rng([MISSING_BEAM_STREAM, cfg.seed, traj.number]))
    return beams, v, build_context(traj, beams)


def measurements_for(estimator: Estimator, beams: np.ndarray, context: Context, v_hat: np.ndarray, cov: np.ndarray,
                     cfg: Config) -> list[Measurement]:
    """The EKF's measurement per ping for ``ekf.update``: the estimator's velocity and covariance
    (``velocity``), or its corrected beams and their variances (``beams``; an estimator without
    ``predict_beams`` is used through the velocity update, with a warning)."""
    mount = DVLMount.from_config(cfg.dvl.lever_arm_m, cfg.dvl.mounting_deg)
    if cfg.ekf.update == "beams" and hasattr(estimator, "predict_beams"):
        corrected, variance = estimator.predict_beams(beams, context)
        T = janus_matrix(cfg.dvl.beam_pitch_deg) if estimator.beam_matrix is None else estimator.beam_matrix
        return beam_updates(corrected, variance, T, mount)
    if cfg.ekf.update == "beams":
        log.warning("ekf.update=beams: %s has no beam-level output; it is used through the velocity update",
                    estimator.name)
    return velocity_updates(v_hat, cov, mount, beams)


def aiding_for(traj: Trajectory, cfg: Config) -> list[list[Measurement]] | None:
    """The configured aiding (``ekf.aiding``) at the trajectory's DVL epochs, simulated from GT
    on its own stream, seeded by (seed, trajectory): the same for every estimator."""
    return simulate_aiding(traj, cfg.ekf, np.random.default_rng([AIDING_STREAM, cfg.seed, traj.number]))


def filter_run(traj: Trajectory, v_hat: np.ndarray, cov: np.ndarray, cfg: EKFConfig,
               mount: DVLMount = DVLMount(), aids: list[list[Measurement]] | None = None
               ) -> tuple[EKFResult, dict[str, Any]]:
    """``navigate`` with velocity updates: the estimator's velocity and covariance (adaptive R)."""
    return navigate(traj, velocity_updates(v_hat, cov, mount), cfg, aids)


def navigation_scores(traj: Trajectory, t: np.ndarray, pos: np.ndarray, v_ned: np.ndarray, euler: np.ndarray
                      ) -> dict[str, Any]:
    """A navigation solution at epochs t (E,) against GT: the RMSE of velocity and attitude, the
    horizontal position RMSE over the run and the final error (a single noisy sample)."""
    gt, idx = traj.gt, gt_epochs(traj, t)
    position, percent = horizontal_error_final(pos[:, 0], pos[:, 1], gt.lat[idx], gt.lon[idx], gt.alt[idx])
    return {"ekf_rmse": navigation_rmse(v_ned, euler, gt.v_ned[idx], gt.euler[idx]),
            "position_rmse_m": horizontal_error_rmse(pos[:, 0], pos[:, 1], gt.lat[idx], gt.lon[idx], gt.alt[idx]),
            "position_error_final_m": position, "position_error_final_percent": percent}


def navigate(traj: Trajectory, measurements: list[Measurement], cfg: EKFConfig,
             aids: list[list[Measurement]] | None = None) -> tuple[EKFResult, dict[str, Any]]:
    """Run the EKF through one measurement model per DVL ping (``mission.forward``, with each
    epoch's aiding ``aids``), smooth it with ``ekf.smoother=rts``, and score it (``filter_scores``)."""
    res = forward(traj, measurements, cfg, aids)
    return res, filter_scores(traj, res, smooth(res) if cfg.smoother == "rts" else None)


def filter_scores(traj: Trajectory, res: EKFResult, smoothed: Solution | None = None) -> dict[str, Any]:
    """A forward run against GT: RMSEs, position RMSE and final error, NEES, the mean NIS of the
    DVL updates scaled to 3 degrees of freedom (``3 sum NIS / sum dof``: 3 for a consistent
    filter), what happened to each measurement, and the scores of its ``smoothed`` solution when
    given (``smoothed``, see ``smoothed_scores``)."""
    gt, idx = traj.gt, gt_epochs(traj, res.t)
    err = np.concatenate([res.v_ned - gt.v_ned[idx],
                          attitude_error(res.C, euler_to_dcm(gt.euler[idx]))], axis=1)
    V, PSI = res.layout["v"], res.layout["psi"]
    used = np.isin(res.status, ("updated", "partial"))
    scores = {
        **navigation_scores(traj, res.t, res.pos, res.v_ned, res.euler),
        "nees_velocity": float(nees(err[:, :3], res.P[:, V, V]).mean()),
        "nees_attitude": float(nees(err[:, 3:], res.P[:, PSI, PSI]).mean()),
        "nis_mean": float(3.0 * res.nis[used].sum() / res.dof[used].sum()) if used.any() else float("nan"),
        "ekf_measurements": res.counts,
    }
    if smoothed is not None:
        scores["smoothed"] = smoothed_scores(smoothed, traj)
    return scores


def smoothed_scores(sm: Solution, traj: Trajectory) -> dict[str, Any]:
    """The smoothed solution against GT: ``{ekf_rmse, position_rmse_m, position_error_final_m}``."""
    scores = navigation_scores(traj, sm.t, sm.pos, sm.v_ned, sm.euler)
    return {k: scores[k] for k in ("ekf_rmse", "position_rmse_m", "position_error_final_m")}


def dvl_calibration(res: EKFResult, traj: Trajectory, cfg: Config) -> dict[str, dict[str, Any]]:
    """The DVL states' final estimates and std beside the truth of the run's beams: eq. (eqn:7)'s
    configured error and, when the beams come from the recorded DVL velocity (``data.truth`` dvl or smoothed),
    that velocity's own error against GT (``calibrate.recorded_dvl_error``), both parts recorded.
    Beams of eq. (eqn:7) from v_dvl = (1 + s_r)(I - [phi_r x]) u read (1 + s)(I - [phi x]) u + b with
    s = (1 + s_c)(1 + s_r) - 1, phi = phi_c + phi_r (phi_c: the true mounting of ``dvl.true_mounting_deg``
    against the configured one, to first order), b = b_c. Vectors are keyed by axis or beam number.
    The truth is that of the raw beams: an estimator that corrects them leaves its own residual."""
    L, P, final = res.layout, res.P[-1], res.dvl[-1]
    recorded = {}
    if VelocityTruth(cfg.data.truth) is not VelocityTruth.gt:
        mount = DVLMount.from_config(cfg.dvl.lever_arm_m, cfg.dvl.mounting_deg)
        recorded = recorded_dvl_error(traj, mount.lever_arm, mount.C_bd, list(cfg.ekf.dvl_states))
    s_c, b_c = cfg.dvl.scale_factor, np.broadcast_to(np.asarray(cfg.dvl.bias, dtype=float), (4,))
    phi_c = log_so3(error_scenario(cfg.dvl)["C_rel"].T)  # C_rel = exp(-[phi x]) ~ I - [phi x]
    # the estimate (position in the (8,) DVL vector), the configured and recorded truth, the total, a unit, keys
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
    return out


def ins_rmse(traj: Trajectory) -> dict[str, float]:
    """Pure INS dead reckoning from the same GT start, scored like the EKF: the ceiling."""
    ins_idx, ins = dead_reckon(traj.imu, traj.gt)
    return navigation_rmse(np.array([s.v for s in ins]), dcm_to_euler(np.array([s.C for s in ins])),
                           traj.gt.v_ned[ins_idx], traj.gt.euler[ins_idx])


def score_velocity(traj: Trajectory, v_hat: np.ndarray, cov: np.ndarray, v: np.ndarray) -> dict[str, Any]:
    """Per-ping scores of an estimate (M, 3) with covariance (M, 3, 3) against the target v (M, 3):
    RMSE, 2-sigma coverage (also per third of the speed range), what a filter keeps of the error
    (mean, low-frequency RMSE, lag-1 autocorrelation) and the final error of DVL-only dead
    reckoning with the GT attitude."""
    gt_epochs(traj, traj.dvl.t)  # DVL pings are GT epochs, as dead reckoning assumes
    return {"velocity_rmse": velocity_rmse(v_hat, v), "coverage_2sigma": coverage_2sigma(v_hat, v, cov),
            "coverage_2sigma_by_speed": coverage_by_speed(v_hat, v, cov),
            "velocity_error": velocity_error_stats(v_hat, v, traj.dvl.t),
            "dr_position_error_final_m": dead_reckoning_error_final(v_hat, traj.gt)}


def references(traj: Trajectory, beams: np.ndarray, context: Context, v: np.ndarray, cfg: Config,
               aids: list[list[Measurement]] | None = None) -> dict[str, Any]:
    """The yardsticks every estimator is shown beside: the calibrated-LS ``oracle`` (true beam
    error model removed, honest R) per ping and through the EKF with the run's update type and
    aiding, and the perfect-aiding ``floor`` (the EKF fed the target velocity with R =
    FLOOR_R_STD^2 I, the same aiding). Both know the DVL's errors, so their filter estimates no
    DVL state."""
    oracle_model = CalibratedLS(cfg.dvl)
    oracle_v, oracle_cov = oracle_model.predict(beams)
    oracle = score_velocity(traj, oracle_v, oracle_cov, v)
    floor: dict[str, Any] = {}
    if cfg.ekf.enabled:
        ekf = dataclasses.replace(cfg.ekf, dvl_states=[])
        nav = navigate(traj, measurements_for(oracle_model, beams, context, oracle_v, oracle_cov, cfg), ekf, aids)[1]
        oracle.update({k: nav[k] for k in ("ekf_rmse", "position_error_final_m", "position_rmse_m", "nis_mean",
                                           "smoothed") if k in nav})
        mount = DVLMount.from_config(cfg.dvl.lever_arm_m, cfg.dvl.mounting_deg)
        floor_R = np.broadcast_to(FLOOR_R_STD**2 * np.eye(3), (len(v), 3, 3))
        nav = filter_run(traj, v, floor_R, ekf, mount, aids)[1]
        floor = {k: nav[k] for k in ("ekf_rmse", "position_error_final_m", "position_rmse_m")}
    return {"oracle": oracle, "floor": floor}


def ekf_frame(sol: Solution, traj: Trajectory, layout: StateLayout) -> pd.DataFrame:
    """A navigation solution's time series (the filter's, or the smoother's): NED velocity, Euler
    angles [deg], position, bias estimates, the DVL states the layout has (misalignment in deg),
    P diagonal (as std), errors against GT, and for the filter the measurement status per epoch."""
    idx = gt_epochs(traj, sol.t)
    sd = np.sqrt(np.diagonal(sol.P, axis1=1, axis2=2))
    euler_deg = np.rad2deg(sol.euler)
    cols = {"t": sol.t, "lat": sol.pos[:, 0], "lon": sol.pos[:, 1], "alt": sol.pos[:, 2],
            "gt_lat": traj.gt.lat[idx], "gt_lon": traj.gt.lon[idx]}
    V, PSI = layout["v"].start, layout["psi"].start
    for i, key in enumerate(NAV_KEYS):
        value = sol.v_ned[:, i] if i < 3 else euler_deg[:, i - 3]
        ref = traj.gt.v_ned[idx, i] if i < 3 else np.rad2deg(traj.gt.euler[idx, i - 3])
        cols[key] = value
        cols[key.replace("_deg", "_err_deg") if i >= 3 else f"{key}_err"] = (
            value - ref if i < 3 else np.rad2deg(wrap_angle(np.deg2rad(value - ref))))
        cols[f"P_{key}"] = sd[:, V + i] if i < 3 else np.rad2deg(sd[:, PSI + i - 3])
    for i, axis in enumerate("xyz"):
        cols[f"b_a_{axis}"], cols[f"b_g_{axis}"] = sol.b_a[:, i], sol.b_g[:, i]
        cols[f"P_b_a_{axis}"], cols[f"P_b_g_{axis}"] = sd[:, layout["b_a"].start + i], sd[:, layout["b_g"].start + i]
    if "p" in layout:
        for i, label in enumerate(LABELS["p"]):
            cols[f"P_{label}_m"] = sd[:, layout["p"].start + i]
    dvl_columns = {"scale_factor": (slice(0, 1), 1.0, ""), "misalignment": (slice(1, 4), np.rad2deg(1.0), "_deg"),
                   "beam_bias": (slice(4, 8), 1.0, "")}
    for name, (part, unit, suffix) in dvl_columns.items():
        if name in layout:
            for i, label in enumerate(LABELS[name]):
                cols[f"{label}{suffix}"] = sol.dvl[:, part][:, i] * unit
                cols[f"P_{label}{suffix}"] = sd[:, layout[name].start + i] * unit
    if isinstance(sol, EKFResult):
        cols["status"], cols["beams"] = sol.status, sol.beams
    return pd.DataFrame(cols)


def r_frame(t: np.ndarray, cov: np.ndarray) -> pd.DataFrame:
    """The measurement-noise trace R_k: time and per-axis std [m/s]."""
    sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    return pd.DataFrame({"t": t, "std_x": sd[:, 0], "std_y": sd[:, 1], "std_z": sd[:, 2]})


def rmse_table(metrics: dict[str, Any]) -> str:
    """The run's results as text: per ping (RMSE, low-frequency RMSE, DVL-only dead reckoning)
    and through the EKF, each trajectory with the calibrated-LS oracle and the floor beside it."""
    name = metrics["estimator"]
    rows = [f"{'traj':>5} {'method':>13} {'x':>7} {'y':>7} {'z':>7} {'norm':>7} {'lf_x':>7} {'lf_y':>7} {'dr_m':>7}"
            f"   velocity RMSE, low-frequency RMSE [m/s], DVL-only dead reckoning [m]"]
    for n, m in metrics["trajectories"].items():
        for label, r in ((name, m), ("oracle", m["oracle"])):
            v, lf = r["velocity_rmse"], r["velocity_error"]["lowfreq_rmse"]
            rows.append(f"{n:>5} {label:>13} {v['x']:7.4f} {v['y']:7.4f} {v['z']:7.4f} {v['norm']:7.4f} "
                        f"{lf['x']:7.4f} {lf['y']:7.4f} {r['dr_position_error_final_m']:7.2f}")
    if any("ekf_rmse" in m for m in metrics["trajectories"].values()):
        rows.append(f"{'traj':>5} {'method':>13} " + " ".join(f"{k:>9}" for k in NAV_KEYS) + f" {'pos_m':>7} {'nis':>6}"
                    "   EKF RMSE vs GT")
        for n, m in metrics["trajectories"].items():
            for label, r in ((name, m), ("oracle", m["oracle"]), ("floor", m["floor"]), ("pure INS", None)):
                e = m["ins_rmse"] if r is None else r["ekf_rmse"]
                pos = "" if r is None else f" {r['position_error_final_m']:7.2f}"
                nis = f" {r['nis_mean']:6.2f}" if r is not None and "nis_mean" in r else ""
                rows.append(f"{n:>5} {label:>13} " + " ".join(f"{e[k]:9.4f}" for k in NAV_KEYS) + pos + nis)
    return "\n".join(rows)


def flat_metrics(n: int, result: dict[str, Any]) -> dict[str, float]:
    """MLflow metric names for one trajectory's results: ``traj12/ekf_rmse_yaw_deg``,
    ``traj12/velocity_error_mean_x``, ``traj12/floor_ekf_rmse_v_north`` etc."""
    def flatten(prefix: str, tree: Any) -> dict[str, float]:
        if isinstance(tree, dict):
            return {k: v for key, value in tree.items() for k, v in flatten(f"{prefix}_{key}", value).items()}
        return {prefix: float(tree)}

    return {f"traj{n}/{k[1:]}": v for k, v in flatten("", result).items()}


#: Config parts that do not change a result, left out of its key.
NOT_IN_KEY = ("tracking", "progress", "cache_dir", "figures")


#: Config keys added after results and models were cached, at the value that reproduces what was
#: computed before them (issue 19: the DVL error scenarios, the simulator's straight missions, the
#: sensor's noise model): left out of every key at that value, so that earlier runs and models keep
#: their keys.
NEUTRAL = {("dvl", "error"): "eqn7", ("dvl", "true_mounting_deg"): None, ("dvl", "beam_scale"): [0.0] * 4,
           ("dvl", "noise_speed_coeff"): 0.0, ("data", "sim", "straight"): [], ("estimator", "noise_model"): "constant"}


def keyed(params: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``params`` less the ``NEUTRAL`` keys at their neutral value, and less
    ``data.labels`` unless the labels are used (``data.truth=smoothed``)."""
    out = copy.deepcopy(params)
    for *path, key in NEUTRAL:
        node = out
        for part in path:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict) and key in node and node[key] == NEUTRAL[(*path, key)]:
            del node[key]
    if "data" in out and out["data"].get("truth") != VelocityTruth.smoothed.value:
        out["data"].pop("labels", None)
    return out


def versioned_key(key: dict[str, Any], training_version: int) -> str:
    """The config key of ``key`` with the estimator's training version; version 1 adds nothing,
    so that models and runs made before versions existed keep their keys."""
    return tracking.config_key(key if training_version == 1 else {**key, "training_version": training_version})


def result_key(params: dict[str, Any], training_version: int) -> str:
    """What a run's results depend on: the config, and the estimator's training version."""
    return versioned_key({k: v for k, v in keyed(params).items() if k not in NOT_IN_KEY}, training_version)


def model_key(params: dict[str, Any], root: Path, estimator: Estimator) -> str:
    """What a trained model depends on: estimator (less its prediction-only settings, with its
    training version), beams, training split, seed and the data."""
    params = keyed(params)
    data = {k: params["data"][k] for k in ("train", "truth", "sim", "labels") if k in params["data"]}
    settings = {k: v for k, v in params["estimator"].items() if k not in estimator.prediction_settings}
    labelling = {"ekf": params["ekf"]} if "labels" in data else {}  # the smoother's settings make the labels
    return versioned_key({"estimator": settings, "error_model": params["error_model"], "dvl": params["dvl"],
                          "data": data, "root": str(root.resolve()), "seed": params["seed"], **labelling},
                         estimator.training_version)


def configured_estimator(cfg: Config) -> Estimator:
    """The ``estimator`` with the ``error_model``'s treatment of its R_k."""
    def build() -> Estimator:
        return build_estimator(cfg.estimator, cfg.dvl.beam_pitch_deg, progress=cfg.progress)

    if cfg.error_model.name == "white":
        return build()
    if cfg.error_model.name == "gauss_markov":
        return GaussMarkovR(build, cfg.error_model.folds, 1.0 / cfg.data.dvl_rate_hz)
    raise ValueError(f"error_model.name must be 'white' or 'gauss_markov', got {cfg.error_model.name!r}")


@contextmanager
def replaced_atomically(path: Path, suffix: str = "") -> Iterator[Path]:
    """A temporary file of this process beside ``path`` (ending in ``suffix``, for writers that
    append one), renamed onto ``path`` once the block has written it: a reader never sees half a
    file, and a killed writer leaves only the temporary one."""
    tmp = path.with_suffix(f".{os.getpid()}.tmp{suffix}")
    yield tmp
    tmp.replace(path)


#: A training set: per trajectory its beams (M, 4), labels (M, 3) and context.
Pairs = list[tuple[np.ndarray, np.ndarray, Context]]


def training_set(cfg: Config, params: dict[str, Any], root: Path, train: list[Trajectory]
                 ) -> tuple[Pairs, dict[str, Any] | None]:
    """The synthesised beams of ``train`` with their labels: the target velocity, or with
    ``data.truth=smoothed`` the smoother's labels (``dvlprob.labels``) on the trajectories that
    ``check-data`` passes, cached in ``cfg.cache_dir/labels`` by what makes them. Returns the
    pairs, and for smoothed labels what they are: ``{rmse, mean, raw_ls, pings, trajectories,
    left_out}`` (``labels.label_quality``)."""
    if VelocityTruth(cfg.data.truth) is not VelocityTruth.smoothed:
        return [synthesize_beams(t, cfg) for t in train], None
    used, left_out = labels.select(train, cfg)
    pairs = [synthesize_beams(t, cfg) for t in used]
    p = keyed(params)
    key = tracking.config_key({"data": {k: p["data"][k] for k in ("train", "sim", "labels")}, "dvl": p["dvl"],
                               "ekf": p["ekf"], "seed": p["seed"], "root": str(root.resolve()),
                               "labelled": [t.number for t in used]})
    path = Path(cfg.cache_dir) / "labels" / f"{key}.npz" if cfg.cache_dir else None
    if path is not None and path.is_file():
        cached = np.load(path)
        velocity = [cached[str(t.number)] for t in used]
    else:
        velocity = [labels.label_velocity(t, b, cfg) for t, (b, _, _) in zip(used, pairs)]
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            with replaced_atomically(path, ".npz") as tmp:  # np.savez appends .npz to a name without it
                np.savez(tmp, **{str(t.number): v for t, v in zip(used, velocity)})
    info = {**labels.label_quality(used, velocity, [b for b, _, _ in pairs], cfg),
            "trajectories": [t.number for t in used], "left_out": {str(n): f for n, f in left_out.items()}}
    return [(b, v, c) for (b, _, c), v in zip(pairs, velocity)], info


def trained_estimator(cfg: Config, params: dict[str, Any], root: Path, pairs: Pairs):
    """The configured estimator fitted on the training ``pairs`` (``training_set``), loaded from
    ``cfg.cache_dir`` when the same config trained it before. Returns it and its training time
    (0 when cached). Parallel sweep jobs that need the same model train it once: the first holds
    the model's lock while it trains, the others wait for it and load the result."""
    estimator = configured_estimator(cfg)
    key = model_key(params, root, estimator)
    if not cfg.cache_dir:
        return fitted(estimator, pairs)
    path = Path(cfg.cache_dir) / f"{estimator.name}-{key}.pt"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if path.is_file():
            try:
                estimator.load(path)
                log.info("trained model from cache %s", path)
                return estimator, 0.0
            except (KeyError, RuntimeError, ValueError) as e:  # saved by an older version of the model
                log.warning("cached model %s does not load (%r): training again", path, e)
                estimator = configured_estimator(cfg)
        estimator, seconds = fitted(estimator, pairs)
        with replaced_atomically(path) as tmp:
            estimator.save(tmp)
    return estimator, seconds


def fitted(estimator: Estimator, pairs: Pairs) -> tuple[Estimator, float]:
    """The estimator trained on ``pairs`` less the pings without a label (NaN: the smoother's
    GT start), and the training time [s]."""
    beams, v = np.concatenate([b for b, _, _ in pairs]), np.concatenate([v for _, v, _ in pairs])
    context = Context.concat([c for _, _, c in pairs])
    labelled = np.isfinite(v).all(1)
    if not labelled.all():
        beams, v, context = beams[labelled], v[labelled], context[labelled]
    start = time.perf_counter()
    estimator.fit(beams, v, context)
    return estimator, time.perf_counter() - start


@contextmanager
def job_lock(cache_dir: str | None, key: str) -> Iterator[None]:
    """One job per config at a time across processes and sweeps (an flock in ``cache_dir/locks``):
    a second sweep's job of the same config waits, then finds it FINISHED. No-op without a cache."""
    if not cache_dir:
        yield
        return
    path = Path(cache_dir) / "locks" / f"{key}.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, or the process dies
        yield


def completed_folder(cache_dir: str | None, key: str) -> Path | None:
    """The run folder of an earlier job of this config whose metrics.json is complete (its
    tracking may have failed), from ``cache_dir/results/<key>.json``."""
    pointer = Path(cache_dir) / "results" / f"{key}.json" if cache_dir else None
    if pointer is None or not pointer.is_file():
        return None
    folder = Path(json.loads(pointer.read_text())["run_dir"])
    metrics = folder / "metrics.json"
    return folder if metrics.is_file() and json.loads(metrics.read_text()).get("complete") else None


def record_completed(cache_dir: str | None, key: str, folder: Path) -> None:
    """Point ``cache_dir/results/<key>.json`` at a complete run folder (written atomically)."""
    if not cache_dir:
        return
    pointer = Path(cache_dir) / "results" / f"{key}.json"
    pointer.parent.mkdir(parents=True, exist_ok=True)
    with replaced_atomically(pointer) as tmp:
        tmp.write_text(json.dumps({"run_dir": str(folder.resolve())}))


#: Where each file of a run folder goes among the MLflow run's artifacts (by name prefix).
ARTIFACT_FOLDERS = {"R_traj": "R", "ekf_traj": "ekf", "smoothed_traj": "ekf"}


def log_folder(mlrun: tracking.Run, folder: Path) -> None:
    """Log a run folder to its MLflow run: the metrics of metrics.json (per trajectory, training
    time, the Gauss-Markov model), the model as tags, a description with the headline figures, and
    every file as an artifact."""
    path = folder / "metrics.json"
    if not path.is_file():
        return
    metrics = json.loads(path.read_text())
    mlrun.set_tags({f"model_{k}": str(v) for k, v in metrics.get("model", {}).items()})
    flat = {f"gauss_markov_{k}_{a}": x for k, d in metrics.get("gauss_markov", {}).items() for a, x in d.items()}
    for n, result in metrics["trajectories"].items():
        flat.update(flat_metrics(int(n), result))
    mlrun.log_metrics({**flat, "train_seconds": metrics["train_seconds"]})
    mlrun.set_tags({tracking.NOTE_TAG: headline(metrics)})
    for file in sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")):
        mlrun.log_artifact(file, next((f for pre, f in ARTIFACT_FOLDERS.items() if file.name.startswith(pre)), None))


def headline(metrics: dict[str, Any]) -> str:
    """The run's description in MLflow: per test trajectory the velocity RMSE norm and the EKF
    position error (final and RMSE over the run), beside the calibrated-LS oracle's."""
    rows = [f"**{metrics['estimator']}**, {metrics.get('description', '')}", "",
            "| traj | v RMSE norm [m/s] | EKF final [m] | EKF pos. RMSE [m] | oracle: v norm, final, RMSE |",
            "| --- | --- | --- | --- | --- |"]
    for n, m in metrics["trajectories"].items():
        o = m["oracle"]
        cell = lambda d, k, f: format(d[k], f) if k in d else "-"  # noqa: E731
        rows.append(f"| {n} | {m['velocity_rmse']['norm']:.4f} | {cell(m, 'position_error_final_m', '.2f')} | "
                    f"{cell(m, 'position_rmse_m', '.2f')} | {o['velocity_rmse']['norm']:.4f}, "
                    f"{cell(o, 'position_error_final_m', '.2f')}, {cell(o, 'position_rmse_m', '.2f')} |")
    return "\n".join(rows)


def run_name(cfg: Config, overrides: str | None) -> str:
    """What distinguishes a run: in a sweep the estimator and the job's overrides (Hydra's
    ``override_dirname``), in a single run the estimator and its key settings."""
    if cfg.tracking.run_name:
        return cfg.tracking.run_name
    if overrides:
        return f"{cfg.estimator.name} {overrides}"
    extra = "".join(f" {k}={v}" for k, v in (("update", cfg.ekf.update), ("dvl_states", ",".join(cfg.ekf.dvl_states)),
                                             ("aiding", ",".join(cfg.ekf.aiding)), ("smoother", cfg.ekf.smoother))
                    if v and v not in ("velocity", "none"))
    return (f"{cfg.estimator.name} {cfg.data.name} bias={cfg.dvl.bias:g} scale={cfg.dvl.scale_factor:g} "
            f"noise={cfg.dvl.noise_std:g} seed={cfg.seed}{extra}")


def run(cfg: Config, out_dir: Path, params: dict[str, Any], parent_run_id: str | None = None,
        overrides: str | None = None) -> dict[str, Any] | None:
    """Run one configuration; ``params`` is the resolved config as a plain dict (for MLflow),
    ``overrides`` the job's overrides in a sweep (for the run's name).

    Returns None without work when a FINISHED run of the same config is already tracked; a run
    left RUNNING by a killed job is marked KILLED first (``Tracker.finished``). With tracking on,
    a config whose run folder is complete from an earlier job (whose tracking failed) is logged
    from that folder, not computed again. Otherwise the job computes into ``out_dir``, rewriting ``metrics.json``
    after every test trajectory so that a failure keeps what was done, and logs the folder. When
    the store does not answer the folder is still complete, and the job ends with the
    TrackingUnavailable that names the store.
    """
    key = result_key(params, training_version(cfg.estimator.name))
    tags = {"estimator": cfg.estimator.name, "error_model": cfg.error_model.name}
    name = run_name(cfg, overrides)
    with job_lock(cfg.cache_dir, key):
        tracker = tracking.Tracker(cfg.tracking)
        done = tracker.finished(key)
        if done:
            log.info("config %s already finished as MLflow run %s: skipped", key, done)
            return None
        folder = completed_folder(cfg.cache_dir, key) if cfg.tracking.enabled else None
        if folder is not None:
            log.info("config %s is complete in %s: logged from there, not computed again", key, folder)
            with tracker.run(params, key, tags, parent_run_id, name) as mlrun:
                log_folder(mlrun, folder)
            tracker.raise_if_unavailable()
            return json.loads((folder / "metrics.json").read_text())
        out_dir.mkdir(parents=True, exist_ok=True)
        with tracker.run(params, key, tags, parent_run_id, name) as mlrun:
            try:
                metrics = compute(cfg, out_dir, params, name)
            finally:
                log_folder(mlrun, out_dir)  # what was done, also when the job fails
        record_completed(cfg.cache_dir, key, out_dir)
    tracker.raise_if_unavailable()
    return metrics


def compute(cfg: Config, out_dir: Path, params: dict[str, Any], description: str) -> dict[str, Any]:
    """The job's work, into ``out_dir``: train (or load) the estimator, then per test
    trajectory the per-ping scores, the R trace, the EKF (and smoother) with the oracle and the
    floor beside it, as metrics.json (``complete`` once every trajectory is in), CSVs, PNGs,
    the model and the resolved config."""
    metrics_path = out_dir / "metrics.json"
    validate(cfg)  # before any data is loaded or model trained
    root = resolve_root(cfg.data)
    log.info("data from %s", root)
    train, test = load_split(cfg.data, root, progress=cfg.progress)
    (out_dir / "config_resolved.json").write_text(json.dumps(params, indent=2, default=str))
    pairs, label_info = training_set(cfg, params, root, train)
    estimator, seconds = trained_estimator(cfg, params, root, pairs)
    metrics: dict[str, Any] = {"estimator": estimator.name, "description": description, "train_seconds": seconds,
                               "model": estimator.describe(), "trajectories": {}}
    if label_info is not None:
        metrics["labels"] = label_info
    if isinstance(estimator, GaussMarkovR):  # the identified error model, beside what it did
        gm = estimator.model
        metrics["gauss_markov"] = {k: dict(zip("xyz", map(float, getattr(gm, k))))
                                   for k in ("phi", "tau", "sigma", "inflation")}
    estimator.save(out_dir / "model.pt")
    for traj in test:
        n = traj.number
        beams, v, context = synthesize_beams(traj, cfg)
        v_hat, cov = estimator.predict(beams, context)
        result = score_velocity(traj, v_hat, cov, v)
        flags = check(traj, np.asarray(cfg.dvl.lever_arm_m, dtype=float))["flags"]
        if flags:
            log.warning("test trajectory %d fails the data checks (dvlprob check-data): %s", n, "; ".join(flags))
        result["data_check_flags"] = len(flags)
        r_trace = r_frame(traj.dvl.t, cov)
        r_trace.to_csv(out_dir / f"R_traj{n}.csv", index=False)
        if cfg.figures:
            figures.plot_r_trace(r_trace, f"R std, {estimator.name}, trajectory {n}", out_dir / f"R_traj{n}.png")
        aids = aiding_for(traj, cfg)
        if cfg.ekf.enabled:
            res = forward(traj, measurements_for(estimator, beams, context, v_hat, cov, cfg), cfg.ekf, aids)
            smoothed = smooth(res) if cfg.ekf.smoother == "rts" else None
            result.update(filter_scores(traj, res, smoothed), ins_rmse=ins_rmse(traj))
            if cfg.ekf.dvl_states:
                result["dvl_calibration"] = dvl_calibration(res, traj, cfg)
            frames = {"ekf": ekf_frame(res, traj, res.layout)}
            if smoothed is not None:
                frames["smoothed"] = ekf_frame(smoothed, traj, res.layout)
            for name, frame in frames.items():
                frame.to_csv(out_dir / f"{name}_traj{n}.csv", index=False)
                if cfg.figures:
                    title = f"{'EKF' if name == 'ekf' else 'RTS-smoothed'} errors, {estimator.name}, trajectory {n}"
                    figures.plot_ekf(frame, title, out_dir / f"{name}_traj{n}.png")
        result.update(references(traj, beams, context, v, cfg, aids))
        metrics["trajectories"][str(n)] = result
        metrics_path.write_text(json.dumps(metrics, indent=2))
    metrics["complete"] = True
    metrics_path.write_text(json.dumps(metrics, indent=2))
    return metrics
