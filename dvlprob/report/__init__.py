"""``dvlprob report``: read a sweep back through the MLflow API and write a Markdown report with
the paper's figures and Tables res12/res13 beside the published values.

    dvlprob report [--experiment paper] [--uri sqlite:///runs/mlflow.db] [--out runs/report]

A report drawn from the same runs by the same code is left as it is (``report.key`` beside it).

``runs`` reads the sweep, ``tables`` and ``plots`` make its tables and figures.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pandas as pd

from dvlprob.files import content_digest, digest
from dvlprob.report.runs import ABLATION_KEYS, DROPOUT_ORDER, ERROR_ORDER, collect, in_order, label, trajectories
from dvlprob.report.tables import (NAVIGATION_NOTE, ablation_table, coverage_table, dropout_table, navigation_table,
                                   table)

__all__ = ["collect", "label", "main", "write"]

#: Beside report.md: the digest of what it was drawn from (``drawn_from``). A report whose runs
#: and code are those of its digest is not drawn again.
KEY_FILE = "report.key"
#: The code a report is drawn by: this package and the figures' style.
CODE = [*sorted(Path(__file__).parent.glob("*.py")), Path(__file__).parents[1] / "figures.py"]


def drawn_from(uri: str, experiment: str, runs: pd.DataFrame) -> str:
    """A digest of what a report shows: the store, the experiment, every row of its runs
    (``collect``: ids, parameters, metrics) and the code that draws it (``CODE``)."""
    rows = runs.sort_index(axis=1).to_json(orient="split", double_precision=15)  # whatever the columns' order
    return digest({"uri": uri, "experiment": experiment, "runs": rows,
                   "code": content_digest(CODE)})


def write(uri: str, experiment: str, out: Path) -> Path:
    """The report of ``experiment``'s runs in ``out/report.md``, with its figures beside it; left
    as it is when it was drawn from the same runs by the same code (``drawn_from``)."""
    runs = collect(uri, experiment)
    key, path = drawn_from(uri, experiment, runs), out / "report.md"
    if unchanged(out, key):
        return path
    out.mkdir(parents=True, exist_ok=True)
    (out / KEY_FILE).unlink(missing_ok=True)
    draw(uri, experiment, runs, out)
    (out / KEY_FILE).write_text(key)
    return path


def unchanged(out: Path, key: str) -> bool:
    """Whether ``out`` holds the report of digest ``key`` with every figure it shows."""
    path, recorded = out / "report.md", out / KEY_FILE
    if not (path.is_file() and recorded.is_file() and recorded.read_text() == key):
        return False
    return all((out / name).is_file() for name in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", path.read_text()))


def draw(uri: str, experiment: str, runs: pd.DataFrame, out: Path) -> None:
    """Write ``out/report.md`` and its figures from the runs of ``collect``."""
    # matplotlib: only when there is something to draw
    from dvlprob.report.plots import error_vs_speed, position_vs_scale, r_std_and_tracks, rmse_vs_bias, scenario_figure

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
    (out / "report.md").write_text("\n".join(lines))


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
