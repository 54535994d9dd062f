"""What a run leaves: its folder (metrics.json, the per-trajectory CSVs and PNGs), the console
table, and the MLflow run logged from that folder (metrics, tags, a headline note, artifacts)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dvlprob import figures, tracking
from dvlprob.config import Config
from dvlprob.data.trajectory import Trajectory
from dvlprob.files import atomic_write
from dvlprob.metrics import NAV_KEYS
from dvlprob.nav.ekf import EKFResult, Solution
from dvlprob.nav.states import DVL_VECTOR, LABELS, StateLayout
from dvlprob.rotations import wrap_angle
from dvlprob.run.scores import Scored


def write_metrics(folder: Path, metrics: dict[str, Any]) -> None:
    """metrics.json of a run folder, written atomically (a reader never sees half of it)."""
    with atomic_write(folder / "metrics.json") as tmp:
        tmp.write_text(json.dumps(metrics, indent=2))


def write_trajectory(folder: Path, traj: Trajectory, scored: Scored, cfg: Config, estimator: str) -> None:
    """A scored trajectory's files: the R trace ``R_trajN.csv``, the filter's and smoother's
    time series ``ekf_trajN.csv`` and ``smoothed_trajN.csv``, with their PNGs when ``figures``."""
    n = traj.number
    r_trace = r_frame(traj.dvl.t, scored.cov)
    r_trace.to_csv(folder / f"R_traj{n}.csv", index=False)
    if cfg.figures:
        figures.plot_r_trace(r_trace, f"R std, {estimator}, trajectory {n}", folder / f"R_traj{n}.png")
    solutions = {"ekf": scored.filtered, "smoothed": scored.smoothed}
    for name, sol in solutions.items():
        if sol is None:
            continue
        frame = ekf_frame(sol, traj, scored.filtered.layout)
        frame.to_csv(folder / f"{name}_traj{n}.csv", index=False)
        if cfg.figures:
            title = f"{'EKF' if name == 'ekf' else 'RTS-smoothed'} errors, {estimator}, trajectory {n}"
            figures.plot_ekf(frame, title, folder / f"{name}_traj{n}.png")


def ekf_frame(sol: Solution, traj: Trajectory, layout: StateLayout) -> pd.DataFrame:
    """A navigation solution's time series (the filter's, or the smoother's): NED velocity, Euler
    angles [deg], position, bias estimates, the DVL states the layout has (misalignment in deg),
    P diagonal (as std), errors against GT, and for the filter the measurement status per epoch."""
    gt = traj.gt.at(sol.t)
    sd = np.sqrt(np.diagonal(sol.P, axis1=1, axis2=2))
    euler_deg = np.rad2deg(sol.euler)
    cols = {"t": sol.t, "lat": sol.pos[:, 0], "lon": sol.pos[:, 1], "alt": sol.pos[:, 2],
            "gt_lat": gt.lat, "gt_lon": gt.lon}
    V, PSI = layout["v"].start, layout["psi"].start
    for i, key in enumerate(NAV_KEYS):
        value = sol.v_ned[:, i] if i < 3 else euler_deg[:, i - 3]
        ref = gt.v_ned[:, i] if i < 3 else np.rad2deg(gt.euler[:, i - 3])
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
    dvl_units = {"scale_factor": (1.0, ""), "misalignment": (np.rad2deg(1.0), "_deg"), "beam_bias": (1.0, ""),
                 "time_offset": (1.0, "_s")}
    for name, (unit, suffix) in dvl_units.items():
        if name in layout:
            for i, label in enumerate(LABELS[name]):
                cols[f"{label}{suffix}"] = sol.dvl[:, DVL_VECTOR[name]][:, i] * unit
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
        return f"{cfg.estimator['name']} {overrides}"
    extra = "".join(f" {k}={v}" for k, v in (("update", cfg.ekf.update), ("dvl_states", ",".join(cfg.ekf.dvl_states)),
                                             ("aiding", ",".join(cfg.ekf.aiding)), ("smoother", cfg.ekf.smoother))
                    if v and v not in ("velocity", "none"))
    return (f"{cfg.estimator['name']} {cfg.data.name} bias={cfg.dvl.bias:g} scale={cfg.dvl.scale_factor:g} "
            f"noise={cfg.dvl.noise_std:g} seed={cfg.seed}{extra}")
