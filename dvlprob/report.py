"""``dvlprob report``: read a sweep back through the MLflow API and write a Markdown report with
the paper's figures and Tables res12/res13 beside the published values.

    dvlprob report [--experiment paper] [--uri sqlite:///runs/mlflow.db] [--out runs/report]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mlflow  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from dvlprob.earth import ned_displacement  # noqa: E402
from dvlprob.figures import FIGSIZE, save  # noqa: E402
from dvlprob.metrics import AXES, NAV_KEYS, SPEED_THIRDS  # noqa: E402

ESTIMATORS = ("ls", "beamsnet", "mogpr", "mogpr_sensor")
#: Estimator settings a kernel ablation varies; runs that differ in them get the ablation table.
ABLATION_KEYS = ("kernels", "ard")
LABELS = {"ls": "LS", "beamsnet": "BeamsNet", "mogpr": "MOGPR", "mogpr_sensor": "MOGPRSensor"}
#: Columns of the navigation table: (metric suffix or None for a separator, header, format).
NAV_TABLE = [("velocity_rmse_norm", "v RMSE norm [m/s]", ".4f"), ("velocity_error_lowfreq_rmse_x", "low-freq. x [m/s]", ".4f"),
             ("velocity_error_lowfreq_rmse_y", "low-freq. y [m/s]", ".4f"), ("dr_position_error_final_m", "DR final [m]", ".2f"),
             ("ekf_rmse_v_north", "EKF v_N [m/s]", ".4f"), ("ekf_rmse_v_east", "EKF v_E [m/s]", ".4f"),
             ("ekf_rmse_v_down", "EKF v_D [m/s]", ".4f"), ("position_rmse_m", "EKF pos. RMSE [m]", ".2f"),
             ("position_error_final_m", "EKF final [m]", ".2f"), ("nis_mean", "NIS", ".2f")]
#: The EKF columns of NAV_TABLE, which the smoothed rows and the floor have.
EKF_COLUMNS = ("ekf_rmse_v_north", "ekf_rmse_v_east", "ekf_rmse_v_down", "position_rmse_m", "position_error_final_m")
COLUMNS = {"v_north": "Velocity North [m/s]", "v_east": "Velocity East [m/s]", "v_down": "Velocity Down [m/s]",
           "roll_deg": "Roll [deg]", "pitch_deg": "Pitch [deg]", "yaw_deg": "Yaw [deg]"}
#: Cohen & Klein, Tables res12 and res13: EKF RMSE per bias [m/s] and estimator, columns NAV_KEYS.
PAPER = {
    "12": {
        0.001: {"ls": [0.076, 0.054, 0.028, 0.591, 0.170, 1.461], "beamsnet": [0.070, 0.046, 0.023, 0.211, 0.154, 1.974],
                "mogpr": [0.057, 0.037, 0.023, 0.409, 0.159, 0.714]},
        0.003: {"ls": [0.076, 0.054, 0.030, 0.593, 0.169, 1.461], "beamsnet": [0.070, 0.046, 0.022, 0.199, 0.157, 1.966],
                "mogpr": [0.057, 0.037, 0.024, 0.413, 0.159, 0.716]},
        0.005: {"ls": [0.076, 0.054, 0.031, 0.595, 0.169, 1.462], "beamsnet": [0.073, 0.046, 0.022, 0.196, 0.155, 2.023],
                "mogpr": [0.057, 0.037, 0.023, 0.410, 0.159, 0.716]},
        0.007: {"ls": [0.076, 0.054, 0.032, 0.597, 0.169, 1.463], "beamsnet": [0.071, 0.046, 0.023, 0.215, 0.154, 1.992],
                "mogpr": [0.057, 0.037, 0.024, 0.412, 0.159, 0.718]},
        0.009: {"ls": [0.076, 0.054, 0.033, 0.600, 0.169, 1.463], "beamsnet": [0.073, 0.046, 0.022, 0.198, 0.154, 2.031],
                "mogpr": [0.057, 0.037, 0.024, 0.411, 0.159, 0.716]},
        0.011: {"ls": [0.076, 0.054, 0.035, 0.602, 0.169, 1.464], "beamsnet": [0.073, 0.046, 0.022, 0.194, 0.155, 2.017],
                "mogpr": [0.057, 0.037, 0.023, 0.412, 0.159, 0.717]},
    },
    "13": {
        0.001: {"ls": [0.082, 0.070, 0.023, 0.107, 0.118, 2.397], "beamsnet": [0.064, 0.058, 0.023, 0.142, 0.116, 1.632],
                "mogpr": [0.074, 0.057, 0.020, 0.101, 0.110, 1.929]},
        0.003: {"ls": [0.082, 0.070, 0.024, 0.106, 0.118, 2.395], "beamsnet": [0.061, 0.055, 0.023, 0.138, 0.115, 1.442],
                "mogpr": [0.074, 0.057, 0.020, 0.101, 0.110, 1.926]},
        0.005: {"ls": [0.082, 0.070, 0.024, 0.106, 0.118, 2.393], "beamsnet": [0.064, 0.059, 0.023, 0.142, 0.116, 1.637],
                "mogpr": [0.074, 0.057, 0.020, 0.101, 0.110, 1.930]},
        0.007: {"ls": [0.082, 0.070, 0.025, 0.106, 0.118, 2.392], "beamsnet": [0.065, 0.059, 0.023, 0.142, 0.117, 1.661],
                "mogpr": [0.074, 0.057, 0.020, 0.101, 0.110, 1.931]},
        0.009: {"ls": [0.082, 0.070, 0.025, 0.105, 0.118, 2.390], "beamsnet": [0.064, 0.059, 0.023, 0.141, 0.116, 1.628],
                "mogpr": [0.074, 0.057, 0.021, 0.101, 0.110, 1.927]},
        0.011: {"ls": [0.082, 0.070, 0.026, 0.105, 0.118, 2.388], "beamsnet": [0.064, 0.059, 0.023, 0.141, 0.116, 1.622],
                "mogpr": [0.074, 0.057, 0.020, 0.101, 0.110, 1.933]},
    },
}


NAVIGATION_NOTE = (
    "Per ping: velocity RMSE against the target, RMS of the 30 s moving average of the error (what a "
    "filter cannot average away) and the final error of DVL-only dead reckoning with the GT attitude. "
    "Through the EKF: RMSE against GT, final horizontal position error and the mean NIS of the DVL "
    "updates (3 for a consistent filter). A per-ping gain that costs navigation is not a gain.")


def collect(uri: str, experiment: str) -> pd.DataFrame:
    """One row per configuration (the newest FINISHED child run per config key, and per row of
    the report: a run made before a config key existed is superseded by a newer one that the
    report shows the same way): run id, estimator, bias, and every logged metric."""
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=[experiment], filter_string="attributes.status = 'FINISHED'")
    if runs.empty:
        raise SystemExit(f"report: no finished runs in MLflow experiment {experiment!r} at {uri}")
    runs = runs[runs["tags.dvlprob.config_key"].notna()].sort_values("start_time", ascending=False)
    runs = runs.drop_duplicates("tags.dvlprob.config_key")
    def param(name: str, default: str | None = None) -> pd.Series:
        """A logged parameter; enum values logged as ``Class.value`` by older runs read as ``value``."""
        if f"params.{name}" not in runs:
            return pd.Series(default, index=runs.index)
        return runs[f"params.{name}"].map(lambda v: v.split(".")[-1] if isinstance(v, str) and v[:1].isupper() else v)

    out = pd.DataFrame({"run_id": runs["run_id"], "estimator": runs["params.estimator.name"],
                        "bias": runs["params.dvl.bias"].astype(float),
                        "scale": param("dvl.scale_factor", "0.0").astype(float),
                        "covariance": param("estimator.covariance"), "error_model": param("error_model.name", "white"),
                        "scenario": param("dvl.scenario", "none"), "update": param("ekf.update", "velocity"),
                        "constraint": param("ekf.motion_constraint", "True"),
                        "dvl_states": param("ekf.dvl_states", "[]"), "aiding": param("ekf.aiding", "[]"),
                        "error": param("dvl.error", "eqn7"), "truth": param("data.truth", "dvl"),
                        "noise_model": param("estimator.noise_model", "constant"),
                        "labels": param("data.labels.source", "smoother"),
                        "linear_mean": param("estimator.linear_mean"),
                        **{k: runs.get(f"params.estimator.{k}") for k in ABLATION_KEYS}})
    out["label"] = [label(*r) for r in out[["estimator", "covariance", "error_model", "update", "constraint", "dvl_states",
                                            "truth", "noise_model", "labels", "linear_mean"]].itertuples(index=False)]
    shown = ["label", "bias", "scale", "scenario", "error", "aiding", *ABLATION_KEYS]
    keep = ~out[shown].astype(str).duplicated()  # runs are newest first
    runs, out = runs[keep.to_numpy()], out[keep]
    metrics = runs[[c for c in runs.columns if c.startswith("metrics.")]]
    metrics.columns = [c[len("metrics."):] for c in metrics.columns]
    return pd.concat([out, metrics], axis=1).reset_index(drop=True)


def label(estimator: str, covariance: str | None, error_model: str | None, update: str | None = "velocity",
          constraint: str | None = "True", dvl_states: str | None = "[]", truth: str | None = "dvl",
          noise_model: str | None = "constant", labels: str | None = "smoother",
          linear_mean: str | None = None) -> str:
    """A row's name: the estimator, ``(honest R)`` for LS with the propagated covariance,
    ``(smoothed labels)`` for a model trained without a reference velocity (``data.truth=smoothed``;
    ``(GT labels)`` with ``data.labels.source=gt``, their bound),
    ``[speed noise]`` for a sensor whose beam noise grows with the speed, ``+ mounting`` for one
    with the DVL's misalignment in its mean,
    ``+ GM R`` with the Gauss-Markov error model, ``+ DVL states (...)`` with DVL error states in the
    filter (``ls_selfcal``), ``[beams]`` with the tightly coupled update, ``[no MC]`` without the
    motion constraint."""
    text = LABELS.get(estimator, estimator)
    if estimator == "ls" and covariance == "propagated":
        text += " (honest R)"
    if truth == "smoothed" and estimator != "ls":
        text += " (GT labels)" if labels == "gt" else " (smoothed labels)"
    text += " + mounting" if linear_mean == "mounting" else ""
    text += " [speed noise]" if noise_model == "speed" else ""
    text += " + GM R" if error_model == "gauss_markov" else ""
    states = json.loads(dvl_states) if isinstance(dvl_states, str) else []
    text += f" + DVL states ({', '.join(states)})" if states else ""
    text += " [beams]" if update == "beams" else ""
    return text + (" [no MC]" if constraint == "False" else "")


#: Columns of the dropout table: (metric suffix, header, format).
DROPOUT_TABLE = [("ekf_rmse_v_north", "EKF v_N [m/s]", ".4f"), ("ekf_rmse_v_east", "EKF v_E [m/s]", ".4f"),
                 ("ekf_rmse_v_down", "EKF v_D [m/s]", ".4f"), ("position_error_final_m", "final [m]", ".2f"),
                 ("ekf_measurements_beams_used", "beams used", ".0f"), ("ekf_measurements_updated", "full", ".0f"),
                 ("ekf_measurements_partial", "partial", ".0f"),
                 ("ekf_measurements_constraint", "constraint only", ".0f"), ("ekf_measurements_nan", "skipped", ".0f")]


#: Missing-beam scenarios (conf/dropout) from none to worst; others follow in name order.
DROPOUT_ORDER = ("none", "p10", "p25", "dead3", "dead12", "outage30", "p25_outage30")


def dropout_table(runs: pd.DataFrame, traj: str) -> str:
    """EKF errors and measurement counts per missing-beam scenario, estimator and update type,
    each scenario closed by the calibrated-LS oracle on the same beams with each update type;
    then the perfect-aiding floor (the target velocity on every ping, so the same in every
    scenario) and pure INS (the ceiling: no DVL at all)."""
    lines = ["| Scenario | Method | " + " | ".join(h for _, h, _ in DROPOUT_TABLE) + " |",
             "|" + " --- |" * (len(DROPOUT_TABLE) + 2)]

    def cells(row: pd.Series, prefix: str) -> str:
        values = [row.get(f"traj{traj}/{prefix}{k}", np.nan) for k, _, _ in DROPOUT_TABLE]
        return " | ".join("" if pd.isna(x) else format(x, f) for x, (_, _, f) in zip(values, DROPOUT_TABLE))

    for scenario in in_order(runs, "scenario", DROPOUT_ORDER):
        block = ordered(runs[runs["scenario"] == scenario])
        for _, row in block.iterrows():
            lines.append(f"| {scenario} | {row['label']} | {cells(row, '')} |")
        for update in sorted(set(block["update"]), key=lambda u: u == "beams"):  # velocity first
            oracle = "*calibrated-LS oracle*" + (" [beams]" if update == "beams" else "")
            lines.append(f"| {scenario} | {oracle} | {cells(block[block['update'] == update].iloc[0], 'oracle_')} |")
    lines.append(f"| (any) | *floor (perfect aiding)* | {cells(runs.iloc[0], 'floor_')} |")
    ins = runs.iloc[0]
    lines.append("| (any) | *pure INS* | " + " | ".join(
        [f"{ins[f'traj{traj}/ins_rmse_{k}']:.4f}" for k in ("v_north", "v_east", "v_down")] + [""] * 5) + " |")
    return "\n".join(lines)


def scenario_figure(runs: pd.DataFrame, out: Path, column: str, order: list[str], metrics: tuple[str, str],
                    name: str) -> Path:
    """Two EKF metrics (``metrics``, e.g. v_N RMSE and final position error) per scenario of
    ``column`` (in ``order``) for each estimator row, with the calibrated-LS oracle of each
    scenario's beams (dashed) and pure INS as the ceiling of v_N, one row of panels per
    trajectory; the legend above the panels."""
    trajs = trajectories(runs)
    fig, axes = plt.subplots(len(trajs), 2, figsize=(FIGSIZE[0], FIGSIZE[1] * 0.45 * len(trajs) + LEGEND_IN),
                             squeeze=False)
    x = np.arange(len(order))
    for row, traj in zip(axes, trajs):
        for label_, group in runs.groupby("label"):
            group = group.set_index(column).reindex(order)
            for ax, metric in zip(row, metrics):
                ax.semilogy(x, group[f"traj{traj}/{metric}"], "o-", label=label_)
        # each scenario's oracle row of the tables: that of its first run in the tables' order
        oracle = pd.DataFrame([ordered(runs[runs[column] == s]).iloc[0] for s in order if (runs[column] == s).any()])
        oracle = oracle.set_index(column).reindex(order)
        for ax, metric in zip(row, metrics):
            if f"traj{traj}/oracle_{metric}" in oracle:
                ax.semilogy(x, oracle[f"traj{traj}/oracle_{metric}"], "k--", label="calibrated-LS oracle")
        if metrics[0] == "ekf_rmse_v_north":
            row[0].axhline(runs[f"traj{traj}/ins_rmse_v_north"].iloc[0], color="k", ls=":", label="pure INS")
        for ax, metric in zip(row, metrics):
            ax.set_xticks(x, order, rotation=30, fontsize=7)
            ax.set(ylabel=FIGURE_LABELS[metric], title=f"trajectory {traj}")
            ax.grid(alpha=0.3)
    fig.tight_layout(rect=(0, 0, 1, 1 - LEGEND_IN / fig.get_figheight()))
    fig.legend(*axes[0][0].get_legend_handles_labels(), loc="upper center", ncol=3, fontsize=7)
    return save(fig, out / name, tight=False)


#: Height kept above ``scenario_figure``'s panels for its legend (three rows of labels) [in].
LEGEND_IN = 0.7
#: Axis labels of ``scenario_figure``'s metrics.
FIGURE_LABELS = {"ekf_rmse_v_north": "EKF v_N RMSE [m/s]", "ekf_rmse_v_east": "EKF v_E RMSE [m/s]",
                 "position_error_final_m": "final position error [m]", "position_rmse_m": "EKF position RMSE [m]"}
#: DVL error scenarios (conf/dvl_error) in the order of the report; others follow in name order.
ERROR_ORDER = ("eqn7", "misalignment", "beam_scale", "speed_noise")


def in_order(runs: pd.DataFrame, column: str, order: tuple[str, ...]) -> list[str]:
    """The values of ``column`` in the runs, those of ``order`` first in its order, then the rest
    by name (``DROPOUT_ORDER`` for ``scenario``, ``ERROR_ORDER`` for ``error``)."""
    present = set(runs[column])
    return [s for s in order if s in present] + sorted(present - set(order))


def ordered(block: pd.DataFrame) -> pd.DataFrame:
    """Rows in the order LS, BeamsNet, MOGPR, MOGPRSensor, then anything else."""
    rank = {e: i for i, e in enumerate(ESTIMATORS)}
    return block.assign(_r=block["estimator"].map(lambda e: rank.get(e, len(rank)))).sort_values(["_r", "label"])


def trajectories(runs: pd.DataFrame) -> list[str]:
    return sorted({c.split("/")[0][4:] for c in runs.columns if c.startswith("traj") and "/velocity_rmse_" in c}, key=int)


def table(runs: pd.DataFrame, traj: str) -> str:
    """Tables res12/res13: rows bias x estimator, best per column and bias in bold; each cell
    ``ours (paper, ours - paper)`` where the paper has the row."""
    head = "| Bias [m/s] | Method | " + " | ".join(COLUMNS[k] for k in NAV_KEYS) + " |"
    lines = [head, "|" + " --- |" * (len(NAV_KEYS) + 2)]
    for bias in sorted(runs["bias"].unique()):
        block = ordered(runs[runs["bias"] == bias])
        values = block[[f"traj{traj}/ekf_rmse_{k}" for k in NAV_KEYS]].to_numpy()
        best = np.nanmin(values, axis=0)
        for (_, row), vals in zip(block.iterrows(), values):
            paper = PAPER.get(traj, {}).get(round(bias, 3), {}).get(row["estimator"])
            is_paper_row = row["label"] == LABELS.get(row["estimator"], row["estimator"])  # the paper's R policy
            cells = []
            for j, x in enumerate(vals):
                cell = f"**{x:.3f}**" if x == best[j] else f"{x:.3f}"
                if paper is not None and is_paper_row:
                    cell += f" ({paper[j]:.3f}, {x - paper[j]:+.3f})"
                cells.append(cell)
            lines.append(f"| {bias:.3f} | {row['label']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def navigation_table(runs: pd.DataFrame, traj: str) -> str:
    """Every estimator judged twice, per ping and by the navigation it produces, each group of
    runs with the same beams (scale factor, bias) and aiding closed by the calibrated-LS oracle
    and the perfect-aiding floor measured on those beams; a run with the RTS smoother has its
    smoothed row below its forward one (the oracle's too)."""
    head = "| Scale | Bias [m/s] | Aiding | Method | " + " | ".join(h for _, h, _ in NAV_TABLE) + " |"
    lines = [head, "|" + " --- |" * (len(NAV_TABLE) + 4)]

    def cells(row: pd.Series, prefix: str, keys=None) -> str:
        out = []
        for key, _, fmt in NAV_TABLE:
            value = row.get(f"traj{traj}/{prefix}{key}", np.nan) if keys is None or key in keys else np.nan
            out.append("" if pd.isna(value) else format(value, fmt))
        return " | ".join(out)

    def smoothed(row: pd.Series, prefix: str) -> pd.Series:
        """The smoothed EKF metrics of a run (``smoothed_ekf_rmse_*``) under the forward names."""
        return pd.Series({f"traj{traj}/{k}": row.get(f"traj{traj}/{prefix}smoothed_{k}", np.nan) for k in EKF_COLUMNS})

    for (scale, bias, aids), block in runs.groupby(["scale", "bias", "aiding"], sort=True):
        block, lead = ordered(block), f"| {scale:g} | {bias:.3f} | {', '.join(json.loads(aids)) or 'none'} |"
        for _, row in block.iterrows():
            lines.append(f"{lead} {row['label']} | {cells(row, '')} |")
            if pd.notna(row.get(f"traj{traj}/smoothed_ekf_rmse_v_north", np.nan)):
                lines.append(f"{lead} {row['label']} (smoothed) | {cells(smoothed(row, ''), '', EKF_COLUMNS)} |")
        first = block.iloc[0]
        lines.append(f"{lead} *calibrated-LS oracle* | {cells(first, 'oracle_')} |")
        if pd.notna(first.get(f"traj{traj}/oracle_smoothed_ekf_rmse_v_north", np.nan)):
            lines.append(f"{lead} *calibrated-LS oracle* (smoothed) | {cells(smoothed(first, 'oracle_'), '', EKF_COLUMNS)} |")
        floor = pd.Series({f"traj{traj}/{k}": first.get(f"traj{traj}/floor_{k}", np.nan) for k in EKF_COLUMNS})
        lines.append(f"{lead} *floor (perfect aiding)* | {cells(floor, '', EKF_COLUMNS)} |")
    return "\n".join(lines)


def coverage_table(runs: pd.DataFrame, traj: str) -> str:
    """Per estimator and third of the speed range, the 2-sigma coverage of its covariance (the
    lowest and highest over the axes; a calibrated Gaussian gives 0.954), with the EKF NIS, then
    the oracle's (the true noise model)."""
    lines = ["| Method | " + " | ".join(f"2σ coverage, {t} speeds" for t in SPEED_THIRDS) + " | NIS |",
             "|" + " --- |" * (len(SPEED_THIRDS) + 2)]

    def cells(row: pd.Series, prefix: str) -> str:
        out = []
        for third in SPEED_THIRDS:
            values = [row.get(f"traj{traj}/{prefix}coverage_2sigma_by_speed_{third}_{a}", np.nan) for a in AXES]
            out.append("" if pd.isna(values).all() else f"{np.nanmin(values):.3f}-{np.nanmax(values):.3f}")
        nis = row.get(f"traj{traj}/{prefix}nis_mean", np.nan)
        return " | ".join(out + ["" if pd.isna(nis) else f"{nis:.2f}"])

    block = ordered(runs)
    for _, row in block.iterrows():
        lines.append(f"| {row['label']} | {cells(row, '')} |")
    lines.append(f"| *calibrated-LS oracle* | {cells(block.iloc[0], 'oracle_')} |")
    return "\n".join(lines)


def position_vs_scale(runs: pd.DataFrame, out: Path) -> Path:
    """Final EKF position error against the scale factor per estimator (largest bias), with the
    oracle and the floor, one panel per trajectory."""
    trajs = trajectories(runs)
    top = runs[runs["bias"] == runs["bias"].max()]
    fig, axes = plt.subplots(1, len(trajs), figsize=(FIGSIZE[0], FIGSIZE[1] * 0.55), squeeze=False)
    for ax, traj in zip(axes[0], trajs):
        key = f"traj{traj}/position_error_final_m"
        for name, group in top.groupby("label"):
            group = group.sort_values("scale")
            ax.plot(group["scale"], group[key], "o-", label=name)
        ref = top.sort_values("scale").drop_duplicates("scale")
        ax.plot(ref["scale"], ref[f"traj{traj}/oracle_position_error_final_m"], "k--", label="calibrated-LS oracle")
        ax.plot(ref["scale"], ref[f"traj{traj}/floor_position_error_final_m"], "k:", label="floor")
        ax.set(xlabel="scale factor [-]", ylabel="final position error [m]",
               title=f"trajectory {traj}, bias {top['bias'].max():.3f} m/s")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    return save(fig, out / "position_vs_scale.png")


def ablation_table(runs: pd.DataFrame, traj: str) -> str:
    """Velocity RMSE [m/s] per kernel set and ARD (the paper's velocity metric), best in bold."""
    keys = ["x", "y", "z", "norm"]
    rows = runs.sort_values(["ard", "kernels"])
    values = rows[[f"traj{traj}/velocity_rmse_{k}" for k in keys]].to_numpy()
    best = values.min(axis=0)
    lines = ["| Kernels | ARD | " + " | ".join(f"v_{k} [m/s]" if k != "norm" else "norm [m/s]" for k in keys) + " |",
             "|" + " --- |" * (len(keys) + 2)]
    for (_, r), vals in zip(rows.iterrows(), values):
        cells = [f"**{x:.4f}**" if x == b else f"{x:.4f}" for x, b in zip(vals, best)]
        lines.append(f"| {r['kernels']} | {r['ard']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def artifact_csv(run_id: str, path: str) -> pd.DataFrame:
    with tempfile.TemporaryDirectory() as tmp:
        return pd.read_csv(mlflow.artifacts.download_artifacts(run_id=run_id, artifact_path=path, dst_path=tmp))


def rmse_vs_bias(runs: pd.DataFrame, traj: str, path: Path) -> Path:
    """The paper's Fig. rmse: velocity RMSE (norm) against the added bias, per estimator."""
    fig, ax = plt.subplots(figsize=(FIGSIZE[0] * 0.7, FIGSIZE[1] * 0.6))
    for name, group in runs[runs["scale"] == runs["scale"].min()].groupby("label"):
        group = group.sort_values("bias")
        ax.plot(group["bias"], group[f"traj{traj}/velocity_rmse_norm"], "o-", label=name)
    ax.set(xlabel="bias [m/s]", ylabel="velocity RMSE [m/s]", title=f"trajectory {traj}")
    ax.grid(alpha=0.3)
    ax.legend()
    return save(fig, path)


def r_std_and_tracks(runs: pd.DataFrame, traj: str, out: Path) -> tuple[Path, Path]:
    """The paper's Fig. mes_cov (R std against time per method, at the largest bias) and the
    north-east tracks of GT and each method's EKF."""
    top = ordered(runs[(runs["bias"] == runs["bias"].max()) & (runs["scale"] == runs["scale"].min())])
    fig_r, axes = plt.subplots(3, 1, figsize=FIGSIZE, sharex=True)
    fig_t, ax_t = plt.subplots(figsize=(FIGSIZE[1], FIGSIZE[1]))
    gt_drawn = False
    for _, row in top.iterrows():
        r = artifact_csv(row["run_id"], f"R/R_traj{traj}.csv")
        for ax, axis in zip(axes, "xyz"):
            ax.plot(r["t"], r[f"std_{axis}"], lw=0.9, label=row["label"])
            ax.set_ylabel(f"std {axis} [m/s]")
        ekf = artifact_csv(row["run_id"], f"ekf/ekf_traj{traj}.csv")
        ref = (ekf["gt_lat"].iloc[0], ekf["gt_lon"].iloc[0], ekf["alt"].iloc[0])
        if not gt_drawn:
            ne = ned_displacement(*ref, ekf["gt_lat"], ekf["gt_lon"], ekf["alt"])
            ax_t.plot(ne[:, 1], ne[:, 0], "k-", lw=2, label="GT")
            gt_drawn = True
        ne = ned_displacement(*ref, ekf["lat"], ekf["lon"], ekf["alt"])
        ax_t.plot(ne[:, 1], ne[:, 0], lw=1, label=row["label"])
    axes[0].legend()
    axes[-1].set_xlabel("t [s]")
    fig_r.suptitle(f"measurement-noise std, trajectory {traj}, bias {runs['bias'].max():.3f} m/s")
    ax_t.set(xlabel="east [m]", ylabel="north [m]", title=f"trajectory {traj}", aspect="equal")
    ax_t.legend()
    ax_t.grid(alpha=0.3)
    return save(fig_r, out / f"r_std_traj{traj}.png"), save(fig_t, out / f"tracks_traj{traj}.png")


def write(uri: str, experiment: str, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    runs = collect(uri, experiment)
    ablation = any(runs[k].nunique() > 1 for k in ABLATION_KEYS)
    errors = runs["error"].nunique() > 1
    what = ("Velocity RMSE of each MOGPR kernel configuration against the reference velocity, best per column "
            "in bold." if ablation else
            "Each DVL error scenario (`conf/dvl_error`) judged per ping and through the EKF, beside the "
            "calibrated-LS oracle that removes the scenario's true error. A-KIT IMU files are the documented "
            "reconstruction (`PROVENANCE.md`)." if errors else
            "EKF RMSE against GT at the 1 Hz epochs; each cell is `ours (paper, ours - paper)`, best per bias and "
            "column in bold. A-KIT IMU files are the documented reconstruction (`PROVENANCE.md`).")
    lines = [f"# dvlprob report: MLflow experiment `{experiment}`", "", f"{len(runs)} configurations from `{uri}`. {what}", ""]
    if not ablation and runs["scale"].nunique() > 1:
        lines += [f"![final position error vs scale factor]({position_vs_scale(runs, out).name})", ""]
    dropout = runs["scenario"].nunique() > 1
    if dropout:
        fig = scenario_figure(runs, out, "scenario", in_order(runs, "scenario", DROPOUT_ORDER),
                              ("ekf_rmse_v_north", "position_error_final_m"), "dropout.png")
        lines += [f"![EKF v_N and final position per missing-beam scenario]({fig.name})", ""]
    if errors:
        fig = scenario_figure(runs, out, "error", in_order(runs, "error", ERROR_ORDER),
                              ("ekf_rmse_v_east", "position_rmse_m"), "dvl_errors.png")
        lines += [f"![EKF v_E and position RMSE per DVL error scenario]({fig.name})", ""]
    for traj in trajectories(runs):
        if ablation:
            lines += [f"## Trajectory {traj}: kernel ablation", "", ablation_table(runs, traj), ""]
            continue
        if dropout:
            lines += [f"## Trajectory {traj}: missing beams", "", dropout_table(runs, traj), ""]
            continue
        if errors:
            for error in in_order(runs, "error", ERROR_ORDER):
                block = runs[runs["error"] == error]
                lines += [f"## Trajectory {traj}, DVL error scenario `{error}`", "", NAVIGATION_NOTE, "",
                          navigation_table(block, traj), "", coverage_table(block, traj), ""]
            continue
        lines += [f"## Trajectory {traj}: per ping and through the EKF", "", NAVIGATION_NOTE, "",
                  navigation_table(runs, traj), ""]
        if f"traj{traj}/ekf_rmse_v_north" not in runs:
            continue
        fig = rmse_vs_bias(runs, traj, out / f"rmse_vs_bias_traj{traj}.png")
        r_fig, track_fig = r_std_and_tracks(runs, traj, out)
        paper_runs = runs[runs["scale"] == 0.0]
        lines += [f"## Trajectory {traj}: the paper's table", "", table(paper_runs, traj) if len(paper_runs) else "", "",
                  f"![velocity RMSE vs bias]({fig.name})", f"![R std vs time]({r_fig.name})",
                  f"![north-east tracks]({track_fig.name})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="dvlprob report", description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", default="paper")
    parser.add_argument("--uri", default="sqlite:///runs/mlflow.db")
    parser.add_argument("--out", default="runs/report", type=Path)
    args = parser.parse_args(argv)
    print(write(args.uri, args.experiment, args.out))
    return 0
