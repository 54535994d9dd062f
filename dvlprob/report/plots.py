"""The report's figures: the paper's Fig. rmse and Fig. mes_cov with the tracks, the final position
against the scale factor, and the EKF per missing-beam or DVL error scenario."""

from __future__ import annotations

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
from dvlprob.report.runs import ordered, trajectories  # noqa: E402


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
        r = artifact_csv(row["run_id"], f"R/R_{traj}.csv")
        for ax, axis in zip(axes, "xyz"):
            ax.plot(r["t"], r[f"std_{axis}"], lw=0.9, label=row["label"])
            ax.set_ylabel(f"std {axis} [m/s]")
        ekf = artifact_csv(row["run_id"], f"ekf/ekf_{traj}.csv")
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


#: Speed bins of ``error_vs_speed``: equal numbers of pings (a test trajectory may hold one
#: speed, 12 does: 2.0-2.2 m/s).
SPEED_BINS = 5


def error_vs_speed(runs: pd.DataFrame, traj: str, out: Path) -> Path:
    """What each model removes of the error against the reference, by speed: per estimator row the
    mean error (estimate - reference) along and across track (x, y) in ``SPEED_BINS`` bins of the
    reference speed with as many pings each, at the bin's mean speed, from its per-ping file
    (``pings/pings_N.csv``). LS's line is the error of the beams as they are; a model's
    distance from it is what it removes."""
    fig, axes = plt.subplots(1, 2, figsize=(FIGSIZE[0], FIGSIZE[1] * 0.5), sharex=True)
    for _, row in ordered(runs).iterrows():
        pings = artifact_csv(row["run_id"], f"pings/pings_{traj}.csv")
        speed = np.linalg.norm(pings[[f"reference_{a}" for a in "xyz"]].to_numpy(), axis=1)
        order = np.argsort(speed)
        bins = [b for b in np.array_split(order, SPEED_BINS) if len(b)]
        for ax, axis in zip(axes, "xy"):
            error = (pings[f"v_{axis}"] - pings[f"reference_{axis}"]).to_numpy()
            ax.plot([speed[b].mean() for b in bins], [np.nanmean(error[b]) for b in bins], "o-", label=row["label"])
    for ax, axis in zip(axes, ("along track (x)", "across track (y)")):
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set(xlabel="speed [m/s]", ylabel="mean error against GT [m/s]", title=f"{axis}, trajectory {traj}")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    return save(fig, out / f"error_vs_speed_traj{traj}.png")
