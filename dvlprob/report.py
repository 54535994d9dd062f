"""``dvlprob report``: read a sweep back through the MLflow API and write a Markdown report with
the paper's figures and Tables res12/res13 beside the published values.

    dvlprob report [--experiment paper] [--uri sqlite:///runs/mlflow.db] [--out runs/report]
"""

from __future__ import annotations

import argparse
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
from dvlprob.metrics import NAV_KEYS  # noqa: E402

ESTIMATORS = ("ls", "beamsnet", "mogpr")
#: Estimator settings a kernel ablation varies; runs that differ in them get the ablation table.
ABLATION_KEYS = ("kernels", "ard")
LABELS = {"ls": "LS", "beamsnet": "BeamsNet", "mogpr": "MOGPR"}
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


def collect(uri: str, experiment: str) -> pd.DataFrame:
    """One row per configuration (the newest FINISHED child run per config key): run id,
    estimator, bias, and every logged metric."""
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=[experiment], filter_string="attributes.status = 'FINISHED'")
    if runs.empty:
        raise SystemExit(f"report: no finished runs in MLflow experiment {experiment!r} at {uri}")
    runs = runs[runs["tags.dvlprob.config_key"].notna()].sort_values("start_time", ascending=False)
    runs = runs.drop_duplicates("tags.dvlprob.config_key")
    out = pd.DataFrame({"run_id": runs["run_id"], "estimator": runs["params.estimator.name"],
                        "bias": runs["params.dvl.bias"].astype(float),
                        **{k: runs.get(f"params.estimator.{k}") for k in ABLATION_KEYS}})
    metrics = runs[[c for c in runs.columns if c.startswith("metrics.")]]
    metrics.columns = [c[len("metrics."):] for c in metrics.columns]
    return pd.concat([out, metrics], axis=1).reset_index(drop=True)


def trajectories(runs: pd.DataFrame) -> list[str]:
    return sorted({c.split("/")[0][4:] for c in runs.columns if c.startswith("traj") and "/velocity_rmse_" in c}, key=int)


def table(runs: pd.DataFrame, traj: str) -> str:
    """Tables res12/res13: rows bias x estimator, best per column and bias in bold; each cell
    ``ours (paper, ours - paper)`` where the paper has the row."""
    head = "| Bias [m/s] | Method | " + " | ".join(COLUMNS[k] for k in NAV_KEYS) + " |"
    lines = [head, "|" + " --- |" * (len(NAV_KEYS) + 2)]
    for bias in sorted(runs["bias"].unique()):
        block = runs[runs["bias"] == bias].set_index("estimator")
        order = [e for e in ESTIMATORS if e in block.index] + [e for e in block.index if e not in ESTIMATORS]
        values = {e: [block.loc[e, f"traj{traj}/ekf_rmse_{k}"] for k in NAV_KEYS] for e in order}
        best = np.nanmin(np.array(list(values.values())), axis=0)
        for e in order:
            paper = PAPER.get(traj, {}).get(round(bias, 3), {}).get(e)
            cells = []
            for j, x in enumerate(values[e]):
                cell = f"**{x:.3f}**" if x == best[j] else f"{x:.3f}"
                if paper is not None:
                    cell += f" ({paper[j]:.3f}, {x - paper[j]:+.3f})"
                cells.append(cell)
            lines.append(f"| {bias:.3f} | {LABELS.get(e, e)} | " + " | ".join(cells) + " |")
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


def artifact_csv(run_id: str, path: str) -> pd.DataFrame:
    with tempfile.TemporaryDirectory() as tmp:
        return pd.read_csv(mlflow.artifacts.download_artifacts(run_id=run_id, artifact_path=path, dst_path=tmp))


def rmse_vs_bias(runs: pd.DataFrame, traj: str, path: Path) -> Path:
    """The paper's Fig. rmse: velocity RMSE (norm) against the added bias, per estimator."""
    fig, ax = plt.subplots(figsize=(FIGSIZE[0] * 0.7, FIGSIZE[1] * 0.6))
    for e, group in runs.groupby("estimator"):
        group = group.sort_values("bias")
        ax.plot(group["bias"], group[f"traj{traj}/velocity_rmse_norm"], "o-", label=LABELS.get(e, e))
    ax.set(xlabel="bias [m/s]", ylabel="velocity RMSE [m/s]", title=f"trajectory {traj}")
    ax.grid(alpha=0.3)
    ax.legend()
    return save(fig, path)


def r_std_and_tracks(runs: pd.DataFrame, traj: str, out: Path) -> tuple[Path, Path]:
    """The paper's Fig. mes_cov (R std against time per method, at the largest bias) and the
    north-east tracks of GT and each method's EKF."""
    top = runs[runs["bias"] == runs["bias"].max()].set_index("estimator")
    fig_r, axes = plt.subplots(3, 1, figsize=FIGSIZE, sharex=True)
    fig_t, ax_t = plt.subplots(figsize=(FIGSIZE[1], FIGSIZE[1]))
    gt_drawn = False
    for e in [e for e in ESTIMATORS if e in top.index]:
        r = artifact_csv(top.loc[e, "run_id"], f"R/R_traj{traj}.csv")
        for ax, axis in zip(axes, "xyz"):
            ax.plot(r["t"], r[f"std_{axis}"], lw=0.9, label=LABELS[e])
            ax.set_ylabel(f"std {axis} [m/s]")
        ekf = artifact_csv(top.loc[e, "run_id"], f"ekf/ekf_traj{traj}.csv")
        ref = (ekf["gt_lat"].iloc[0], ekf["gt_lon"].iloc[0], ekf["alt"].iloc[0])
        if not gt_drawn:
            ne = ned_displacement(*ref, ekf["gt_lat"], ekf["gt_lon"], ekf["alt"])
            ax_t.plot(ne[:, 1], ne[:, 0], "k-", lw=2, label="GT")
            gt_drawn = True
        ne = ned_displacement(*ref, ekf["lat"], ekf["lon"], ekf["alt"])
        ax_t.plot(ne[:, 1], ne[:, 0], lw=1, label=LABELS[e])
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
    what = ("Velocity RMSE of each MOGPR kernel configuration against the reference velocity, best per column "
            "in bold." if ablation else
            "EKF RMSE against GT at the 1 Hz epochs; each cell is `ours (paper, ours - paper)`, best per bias and "
            "column in bold. A-KIT IMU files are the documented reconstruction (`PROVENANCE.md`).")
    lines = [f"# dvlprob report: MLflow experiment `{experiment}`", "", f"{len(runs)} configurations from `{uri}`. {what}", ""]
    for traj in trajectories(runs):
        if ablation:
            lines += [f"## Trajectory {traj}: kernel ablation", "", ablation_table(runs, traj), ""]
            continue
        fig = rmse_vs_bias(runs, traj, out / f"rmse_vs_bias_traj{traj}.png")
        r_fig, track_fig = r_std_and_tracks(runs, traj, out)
        lines += [f"## Trajectory {traj}", "", table(runs, traj), "",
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
