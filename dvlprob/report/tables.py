"""The report's tables: the paper's Tables res12/res13 beside the published values, every
estimator per ping and through the EKF with the oracle and the floor, missing beams, coverage by
speed, the kernel ablation."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from dvlprob.metrics import AXES, NAV_KEYS, SPEED_THIRDS
from dvlprob.report.runs import DROPOUT_ORDER, in_order, ordered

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


#: Columns of the dropout table: (metric suffix, header, format).
DROPOUT_TABLE = [("ekf_rmse_v_north", "EKF v_N [m/s]", ".4f"), ("ekf_rmse_v_east", "EKF v_E [m/s]", ".4f"),
                 ("ekf_rmse_v_down", "EKF v_D [m/s]", ".4f"), ("position_error_final_m", "final [m]", ".2f"),
                 ("ekf_measurements_beams_used", "beams used", ".0f"), ("ekf_measurements_updated", "full", ".0f"),
                 ("ekf_measurements_partial", "partial", ".0f"),
                 ("ekf_measurements_constraint", "constraint only", ".0f"), ("ekf_measurements_nan", "skipped", ".0f")]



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
            is_paper_row = row["label"] == row["title"]  # the paper's R policy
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
    smoothed row below its forward one (the oracle's too); runs judged against GT
    (``data.reference=gt``) also have the floor of the DVL corrected by its linear calibration."""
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
        for prefix, name in (("floor_", "floor (perfect aiding)"), ("floor_corrected_", "floor (corrected DVL)")):
            floor = pd.Series({f"traj{traj}/{k}": first.get(f"traj{traj}/{prefix}{k}", np.nan) for k in EKF_COLUMNS})
            if floor.notna().any():
                lines.append(f"{lead} *{name}* | {cells(floor, '', EKF_COLUMNS)} |")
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
