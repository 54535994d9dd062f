"""``dvlprob report``: read a sweep back through the MLflow API and write a Markdown report with
the paper's figures and Tables res12/res13 beside the published values.

    dvlprob report [--experiment paper] [--uri sqlite:///runs/mlflow.db] [--out runs/report]

``runs`` reads the sweep, ``tables`` and ``plots`` make its tables and figures.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dvlprob.report.plots import error_vs_speed, position_vs_scale, r_std_and_tracks, rmse_vs_bias, scenario_figure
from dvlprob.report.runs import ABLATION_KEYS, DROPOUT_ORDER, ERROR_ORDER, collect, in_order, label, trajectories
from dvlprob.report.tables import (NAVIGATION_NOTE, ablation_table, coverage_table, dropout_table, navigation_table,
                                   table)

__all__ = ["collect", "label", "main", "write"]


def write(uri: str, experiment: str, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    runs = collect(uri, experiment)
    ablation = any(runs[k].nunique() > 1 for k in ABLATION_KEYS)
    errors = runs["error"].nunique() > 1
    against_gt = (runs["reference"] == "gt").all()
    what = ("Every estimator judged against GT at the DVL (`data.reference=gt`): per ping, where the recorded "
            "DVL's own error counts as an error, and through the EKF, beside the floor (perfect aiding by the "
            "recorded DVL) and the floor of the DVL corrected by a linear calibration fitted on the training "
            "trajectories' GT. A-KIT IMU files are the documented reconstruction (`PROVENANCE.md`)." if against_gt else
            "Velocity RMSE of each MOGPR kernel configuration against the reference velocity, best per column "
            "in bold." if ablation else
            "Each DVL error scenario (`conf/dvl_error`) judged per ping and through the EKF, beside the "
            "calibrated-LS oracle that removes the scenario's true error. A-KIT IMU files are the documented "
            "reconstruction (`PROVENANCE.md`)." if errors else
            "EKF RMSE against GT at the 1 Hz epochs; each cell is `ours (paper, ours - paper)`, best per bias and "
            "column in bold. A-KIT IMU files are the documented reconstruction (`PROVENANCE.md`).")
    lines = [f"# dvlprob report: MLflow experiment `{experiment}`", "", f"{len(runs)} configurations from `{uri}`. {what}",
             "", setup(runs), ""]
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
        if against_gt:
            lines += [f"![mean error against GT by speed]({error_vs_speed(runs, traj, out).name})", ""]
            continue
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


def setup(runs) -> str:
    """What the runs assume of the DVL's clock, GT's point and GT's velocity
    (``data.dvl_time_offsets``, ``data.installation``, ``data.gt_velocity``): the paper's own
    setup, or the data's."""
    clocks, points, velocities = (sorted(set(runs[k])) for k in ("clock", "gt_point", "gt_velocity"))
    if clocks == ["none"] and points == ["configured"] and velocities == ["recorded"]:
        return ("The paper's own setup: one clock for the DVL, GT and the IMU (`data.dvl_time_offsets=none`), GT at "
                "its own reference point (`data.installation=configured`) and GT's velocity as recorded "
                "(`data.gt_velocity=recorded`); A-KIT's DVL runs 0.5-1.5 s behind, GT's point is 1.9 m ahead of the "
                "IMU's and GT's velocity disagrees with GT's positions by up to 0.8% (docs/data.md).")
    return (f"DVL clock offsets: {', '.join(clocks)}; GT's point: {', '.join(points)}; GT's velocity: "
            f"{', '.join(velocities)} (`data.dvl_time_offsets`, `data.installation`, `data.gt_velocity`; docs/data.md).")


def parser() -> argparse.ArgumentParser:
    """``dvlprob report``'s options."""
    p = argparse.ArgumentParser(prog="dvlprob report", description=__doc__.splitlines()[0])
    p.add_argument("--experiment", default="paper")
    p.add_argument("--uri", default="sqlite:///runs/mlflow.db")
    p.add_argument("--out", default="runs/report", type=Path)
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    print(write(args.uri, args.experiment, args.out))
    return 0
