"""What a run leaves: its folder (metrics.json, the per-trajectory CSVs and PNGs), the console
table, and the MLflow run logged from that folder (metrics, tags, a headline note, artifacts)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dvlprob import figures, tracking
from dvlprob.data.trajectory import Trajectory
from dvlprob.files import atomic_write
from dvlprob.metrics import NAV_KEYS
from dvlprob.nav.results import EKFResult, Solution
from dvlprob.nav.states import DVL_VECTOR, LABELS, StateLayout
from dvlprob.rotations import wrap_angle
from dvlprob.run.scores import NO_ORACLE, Scored


#: Why a metric can be undefined, by the name of the part of metrics.json it is in (the first that
#: matches, from the metric outwards).
UNDEFINED = {"lowfreq_rmse": "no full 30 s window of finite errors", "acf1": "fewer than two finite errors, or constant",
             "coverage_2sigma_by_speed": "no ping with an estimate in this third of the speed range",
             "nis_mean": "no DVL update was used", "velocity_rmse": "no ping with a velocity estimate and a reference",
             "coverage_2sigma": "no ping with a velocity estimate and a reference",
             "velocity_error": "no ping with a velocity estimate and a reference"}


def defined(tree: Any, path: str = "") -> tuple[Any, dict[str, str]]:
    """``tree`` with every non-finite number replaced by null (valid JSON), and why each is
    undefined, by its path (``trajectories/12/velocity_rmse/x``: ``UNDEFINED``)."""
    if isinstance(tree, dict):
        out, why = {}, {}
        for k, v in tree.items():
            out[k], w = defined(v, f"{path}/{k}" if path else str(k))
            why.update(w)
        return out, why
    if isinstance(tree, list):
        parts = [defined(v, f"{path}/{i}") for i, v in enumerate(tree)]
        return [p for p, _ in parts], {k: w for _, d in parts for k, w in d.items()}
    if isinstance(tree, float) and not np.isfinite(tree):
        reason = next((UNDEFINED[part] for part in reversed(path.split("/")) if part in UNDEFINED),
                      "not defined on this trajectory")
        return None, {path: reason}
    return tree, {}


def write_metrics(folder: Path, metrics: dict[str, Any]) -> None:
    """metrics.json of a run folder, written atomically (a reader never sees half of it): valid
    JSON, an undefined metric null with its reason in ``undefined`` (``defined``)."""
    tree, why = defined(metrics)
    if why:
        tree["undefined"] = why
    with atomic_write(folder / "metrics.json") as tmp:
        tmp.write_text(json.dumps(tree, indent=2, allow_nan=False))


def link_folder(source: Path, folder: Path) -> None:
    """The files of a complete run folder ``source`` in ``folder`` too (hard links, copies across
    file systems), so that the folder a job prints holds its run; files of its own (``app.log``)
    are kept."""
    folder.mkdir(parents=True, exist_ok=True)
    if source.resolve() == folder.resolve():
        return
    for file in (p for p in source.iterdir() if p.is_file() and not (folder / p.name).exists()):
        try:
            os.link(file, folder / file.name)
        except OSError:
            shutil.copy2(file, folder / file.name)


def write_trajectory(folder: Path, traj: Trajectory, scored: Scored, draw: bool, estimator: str) -> None:
    """A scored trajectory's files: the estimate and its reference per ping ``pings_N.csv``,
    the R trace ``R_N.csv``, the filter's and smoother's time series ``ekf_N.csv`` and
    ``smoothed_N.csv`` with their tracks as GeoJSON (``geojson_track``), and their PNGs with
    ``draw`` (``figures``; the error plots where there is GT); N is the mission's name (``Trajectory.label``:
    A-KIT's number, a log's mission name, not its import number)."""
    n = traj.label
    pings_frame(traj.dvl.t, scored.v_hat, scored.reference).to_csv(folder / f"pings_{n}.csv", index=False)
    r_trace = r_frame(traj.dvl.t, scored.cov)
    r_trace.to_csv(folder / f"R_{n}.csv", index=False)
    if draw:
        figures.plot_r_trace(r_trace, f"R std, {estimator}, trajectory {n}", folder / f"R_{n}.png")
    solutions = {"ekf": scored.filtered, "smoothed": scored.smoothed}
    for name, sol in solutions.items():
        if sol is None:
            continue
        frame = ekf_frame(sol, traj, scored.filtered.layout)
        frame.to_csv(folder / f"{name}_{n}.csv", index=False)
        (folder / f"{name}_{n}.geojson").write_text(json.dumps(geojson_track(sol, f"{estimator}, trajectory {n}")))
        if draw and traj.gt is not None:
            title = f"{'EKF' if name == 'ekf' else 'RTS-smoothed'} errors, {estimator}, trajectory {n}"
            figures.plot_ekf(frame, title, folder / f"{name}_{n}.png")


def geojson_track(sol: Solution, name: str) -> dict[str, Any]:
    """A navigation solution's track as a GeoJSON Feature (RFC 7946: WGS-84 longitude, latitude
    [deg], altitude [m]) with its times [s] from the mission's start."""
    coords = np.column_stack([np.rad2deg(sol.pos[:, 1]), np.rad2deg(sol.pos[:, 0]), sol.pos[:, 2]])
    return {"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords.tolist()},
            "properties": {"name": name, "t_s": sol.t.tolist()}}


def ekf_frame(sol: Solution, traj: Trajectory, layout: StateLayout) -> pd.DataFrame:
    """A navigation solution's time series (the filter's, or the smoother's): NED velocity, Euler
    angles [deg], position, bias estimates, the DVL states the layout has (misalignment in deg),
    P diagonal (as std), errors against GT, and for the filter the measurement status per epoch."""
    gt = traj.gt.at(sol.t) if traj.gt is not None else None  # a mission without GT: no error columns
    sd = np.sqrt(np.diagonal(sol.P, axis1=1, axis2=2))
    euler_deg = np.rad2deg(sol.euler)
    cols = {"t": sol.t, "lat": sol.pos[:, 0], "lon": sol.pos[:, 1], "alt": sol.pos[:, 2]}
    if gt is not None:
        cols |= {"gt_lat": gt.lat, "gt_lon": gt.lon}
    V, PSI = layout["v"].start, layout["psi"].start
    for i, key in enumerate(NAV_KEYS):
        value = sol.v_ned[:, i] if i < 3 else euler_deg[:, i - 3]
        cols[key] = value
        if gt is not None:
            ref = gt.v_ned[:, i] if i < 3 else np.rad2deg(gt.euler[:, i - 3])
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


def pings_frame(t: np.ndarray, v_hat: np.ndarray, reference: np.ndarray) -> pd.DataFrame:
    """Per ping: time, the estimate and the reference it is judged against (``data.reference``)
    [m/s], DVL frame."""
    return pd.DataFrame({"t": t, **{f"v_{a}": v_hat[:, i] for i, a in enumerate("xyz")},
                         **{f"reference_{a}": reference[:, i] for i, a in enumerate("xyz")}})


def r_frame(t: np.ndarray, cov: np.ndarray) -> pd.DataFrame:
    """The measurement-noise trace R_k: time and per-axis std [m/s]."""
    sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    return pd.DataFrame({"t": t, "std_x": sd[:, 0], "std_y": sd[:, 1], "std_z": sd[:, 2]})


def rmse_table(metrics: dict[str, Any]) -> str:
    """The run's results as text: per ping (RMSE, low-frequency RMSE, DVL-only dead reckoning)
    and through the EKF, each trajectory with the calibrated-LS oracle and the floor beside it (and
    the corrected-DVL floor where there is one)."""
    name = metrics["estimator"]
    rows = [f"{'traj':>5} {'method':>13} {'x':>7} {'y':>7} {'z':>7} {'norm':>7} {'lf_x':>7} {'lf_y':>7} {'dr_m':>7}"
            f"   velocity RMSE, low-frequency RMSE [m/s], DVL-only dead reckoning [m]"]

    def cell(x: Any, fmt: str) -> str:  # an undefined metric (null in metrics.json) as "-"
        return "-".rjust(int(fmt.split(".")[0])) if x is None or not np.isfinite(x) else format(x, fmt)

    navigated = {n: m for n, m in metrics["trajectories"].items() if m.get("scored") is False}
    scored = {n: m for n, m in metrics["trajectories"].items() if n not in navigated}
    for n, m in scored.items():
        for label, r in ((name, m), *((("oracle", m["oracle"]),) if "oracle" in m else ())):
            v, lf = r["velocity_rmse"], r["velocity_error"]["lowfreq_rmse"]
            rows.append(f"{n:>5} {label:>13} " + " ".join(cell(x, "7.4f") for x in (v["x"], v["y"], v["z"], v["norm"], lf["x"],
                                                                                     lf["y"]))
                        + f" {cell(r['dr_position_error_final_m'], '7.2f')}")
    if any("ekf_rmse" in m for m in scored.values()):
        rows.append(f"{'traj':>5} {'method':>13} " + " ".join(f"{k:>9}" for k in NAV_KEYS) + f" {'pos_m':>7} {'nis':>6}"
                    "   EKF RMSE vs GT")
        for n, m in scored.items():
            extra = (("floor, corr.", m["floor_corrected"]),) if "floor_corrected" in m else ()
            oracle = (("oracle", m["oracle"]),) if "oracle" in m else ()
            for label, r in ((name, m), *oracle, ("floor", m["floor"]), *extra, ("pure INS", None)):
                e = m["ins_rmse"] if r is None else r["ekf_rmse"]
                pos = "" if r is None else f" {r['position_error_final_m']:7.2f}"
                nis = f" {cell(r['nis_mean'], '6.2f')}" if r is not None and "nis_mean" in r else ""
                rows.append(f"{n:>5} {label:>13} " + " ".join(f"{e[k]:9.4f}" for k in NAV_KEYS) + pos + nis)
    if scored and not any("oracle" in m for m in scored.values()):
        rows.append(NO_ORACLE)
    for n, m in navigated.items():
        p, sd = m["final_position"], m.get("final_position_std_m")
        rows.append(f"{n:>5} {name:>13} navigated, not scored (no GT): final {p['lat_deg']:.7f} {p['lon_deg']:.7f} "
                    f"{p['alt_m']:.2f} m" + (f", std N/E/D {sd[0]:.2f}/{sd[1]:.2f}/{sd[2]:.2f} m" if sd else ""))
    return "\n".join(rows)


def flat_metrics(n: str, result: dict[str, Any]) -> dict[str, float]:
    """MLflow metric names for one trajectory's results, by its name ``n``: ``traj12/ekf_rmse_yaw_deg``,
    ``traj12/velocity_error_mean_x``, ``traj12/floor_ekf_rmse_v_north`` etc."""
    def flatten(prefix: str, tree: Any) -> dict[str, float]:
        if isinstance(tree, dict):
            return {k: v for key, value in tree.items() for k, v in flatten(f"{prefix}_{key}", value).items()}
        # an undefined metric is not logged, nor a text (a mission's reason for having no score)
        return {} if tree is None or isinstance(tree, str) else {prefix: float(tree)}

    return {f"traj{n}/{k[1:]}": v for k, v in flatten("", result).items()}


#: Where each file of a run folder goes among the MLflow run's artifacts (by name prefix).
ARTIFACT_FOLDERS = {"R_": "R", "ekf_": "ekf", "smoothed_": "ekf", "pings_": "pings"}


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
        flat.update(flat_metrics(n, result))
    mlrun.log_metrics({**flat, "train_seconds": metrics["train_seconds"]})
    mlrun.set_tags({tracking.NOTE_TAG: headline(metrics)})
    for file in sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")):
        mlrun.log_artifact(file, next((f for pre, f in ARTIFACT_FOLDERS.items() if file.name.startswith(pre)), None))


def headline(metrics: dict[str, Any]) -> str:
    """The run's description in MLflow: per test trajectory the velocity RMSE norm and the EKF
    position error (final and RMSE over the run), beside the calibrated-LS oracle's ("-" where a
    figure is undefined or not computed)."""
    def cell(d: dict[str, Any], *path: str, fmt: str = ".2f") -> str:
        for key in path:
            d = d.get(key) if isinstance(d, dict) else None
        return "-" if d is None or not np.isfinite(d) else format(d, fmt)

    rows = [f"**{metrics['estimator']}**, {metrics.get('description', '')}", "",
            "| traj | v RMSE norm [m/s] | EKF final [m] | EKF pos. RMSE [m] | oracle: v norm, final, RMSE |",
            "| --- | --- | --- | --- | --- |"]
    for n, m in metrics["trajectories"].items():
        o = m.get("oracle", {})  # a mission without GT has none
        rows.append(f"| {n} | {cell(m, 'velocity_rmse', 'norm', fmt='.4f')} | {cell(m, 'position_error_final_m')} | "
                    f"{cell(m, 'position_rmse_m')} | {cell(o, 'velocity_rmse', 'norm', fmt='.4f')}, "
                    f"{cell(o, 'position_error_final_m')}, {cell(o, 'position_rmse_m')} |")
    return "\n".join(rows)
