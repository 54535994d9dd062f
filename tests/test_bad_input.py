"""Real logs are messy (issue 25): one corruption per copy of A-KIT (its other files linked, never
copied into the tree), and bad configs, each caught with an exit status and a message that names
the file or the key, nothing half-written that a rerun would trust, and a rerun after the fix
that computes again."""

import json
import re
from pathlib import Path

import mlflow
import numpy as np
import pandas as pd
import pytest

from dvlprob.data.akit import trajectory_files
from tests.conftest import SMALL_SIM, run_app

#: A DVL sample no AUV makes [m/s] (issue 25's first finding), and one a DVL could report.
SPIKE_MPS, PLAUSIBLE_SPIKE_MPS = 1000.0, 3.0


def corrupted_copy(akit: Path, folder: Path, numbers: list[int], edit: dict | None = None) -> Path:
    """A-KIT's trajectories ``numbers`` under ``folder``, each file a link to the shared one but those
    ``edit`` rewrites: ``{(n, kind): function(DataFrame) -> DataFrame}``."""
    for n in numbers:
        for kind, source in trajectory_files(akit, n).items():
            target = trajectory_files(folder, n)[kind]
            target.parent.mkdir(parents=True, exist_ok=True)
            if (n, kind) in (edit or {}):
                edit[(n, kind)](pd.read_csv(source)).to_csv(target, index=False)
            else:
                target.symlink_to(source)
    return folder


def spiked(speed: float, row: int = 200):
    """An edit that sets one DVL sample's forward velocity to ``speed``."""
    def edit(frame: pd.DataFrame) -> pd.DataFrame:
        frame.iloc[row, 1] = speed
        return frame
    return edit


def app(tmp_path: Path, root: Path, name: str, *overrides: str):
    """``python -m dvlprob`` on ``root`` into ``tmp_path/name``, LS with its honest R trained on 2."""
    return run_app("data=akit", f"data.root={root}", "estimator=ls_honest", "data.train=[2]", "figures=false",
                   f"hydra.run.dir={tmp_path}/{name}", f"cache_dir={tmp_path}/cache", *overrides)


def strict_json(path: Path) -> dict:
    """metrics.json read as strict JSON: a bare NaN is an error, not a float."""
    def refuse(literal):
        raise ValueError(f"{path}: {literal} is not JSON")
    return json.loads(path.read_text(), parse_constant=refuse)


@pytest.mark.slow
def test_spikes_are_missing_pings_or_gated_and_a_fix_in_place_is_new_data(tmp_path, akit_root, store):
    """1000 m/s on trajectory 12 (test) and 2 (training), and on 12 a plausible spike (3 m/s) too:
    the impossible one a missing ping, counted, the plausible one in the data, where the
    innovation gate takes it; ``check-data`` flags it and exits 4. Then the files fixed in place:
    the rerun does not take the finished run or the cached model of the spiked data (trained again:
    the clean result, nothing gated), the spiked run's final position error is the clean one's
    (within 10%; 1014.6 m before, against 3.7 m clean) and calibrate's lever arm on the spiked 2
    within 0.05 m of the clean; with unchanged data a rerun is skipped, and a touch changes nothing."""
    def both(frame: pd.DataFrame) -> pd.DataFrame:
        return spiked(PLAUSIBLE_SPIKE_MPS, row=300)(spiked(SPIKE_MPS)(frame))

    root = corrupted_copy(akit_root, tmp_path / "copy", [2, 12], {(12, "DVL"): both, (2, "DVL"): spiked(SPIKE_MPS)})
    tracked = ["data.test=[12]", f"tracking.uri={store}", f"tracking.artifact_root={tmp_path}/artifacts"]
    first = app(tmp_path, root, "first", *tracked)
    assert first.returncode == 0, first.stderr
    assert "1 DVL sample(s) faster than dvl.max_speed_mps=10 are missing pings" in first.stderr
    commands = ["data=akit", f"data.root={root}", "data.train=[2]", "data.test=[12]", f"cache_dir={tmp_path}/cache"]
    check = run_app("check-data", *commands)
    assert check.returncode == 4 and "impossible DVL sample" in check.stdout and "[2, 12]" in check.stderr
    out = tmp_path / "cal.json"
    assert run_app("calibrate", *commands, "--json", str(out)).returncode == 0
    lever = [json.loads(out.read_text())["installation"][f"lever_{a}_m"]["value"] for a in "xyz"]
    for n in (2, 12):  # the fix, in place
        path = trajectory_files(root, n)["DVL"]
        pd.read_csv(trajectory_files(akit_root, n)["DVL"]).to_csv(path, index=False)
    second = app(tmp_path, root, "second", *tracked)
    assert second.returncode == 0 and "already finished" not in second.stdout, second.stdout + second.stderr
    assert "trained on other data" in second.stderr
    spiked_m, clean_m = (strict_json(tmp_path / k / "metrics.json") for k in ("first", "second"))
    gated = [m["trajectories"]["12"]["ekf_measurements"]["gated"] for m in (spiked_m, clean_m)]
    assert gated[0] >= 1 and gated[1] == 0, gated
    final = [m["trajectories"]["12"]["position_error_final_m"] for m in (spiked_m, clean_m)]
    assert final[0] == pytest.approx(final[1], rel=0.1), final
    # the DVL sits at the IMU: the calibrated lever arm is GT's point from the IMU, negated
    np.testing.assert_allclose(lever, -np.asarray(clean_m["installation"]["gt_lever_arm_m"]), atol=0.05)
    for n in (2, 12):
        trajectory_files(root, n)["DVL"].touch()
    again = app(tmp_path, root, "third", *tracked)
    assert "already finished (MLflow), skipped" in again.stdout
    mlflow.set_tracking_uri(store)
    runs = mlflow.search_runs(experiment_names=["dvlprob"], output_format="list")
    assert len(runs) == 2 and len({r.data.tags["dvlprob.data_key"] for r in runs}) == 2  # the spiked data's, the fixed


def test_a_truncated_imu_file_is_an_error_naming_both_spans(tmp_path, akit_root):
    """The IMU file of 13 cut at a line boundary (its first 200 s): exit 2 naming the file and both
    spans, for a job and for check-data (before: exit 0, the filter over 199 of 398 epochs)."""
    root = corrupted_copy(akit_root, tmp_path / "cut", [2, 13], {(13, "IMU"): lambda f: f[f.iloc[:, 0] < 200.0]})
    proc = app(tmp_path, root, "cut", "data.test=[13]", "tracking=off")
    assert proc.returncode == 2
    assert re.search(r"IMU_trajectory13.csv: spans 0.9\d-(199.9\d|200.00) s, short of GT_trajectory13.csv's 0.00-400.00 s",
                     proc.stderr.strip().splitlines()[-1]), proc.stderr  # the error is the last line of stderr
    assert not (tmp_path / "cut" / "metrics.json").exists()
    assert run_app("check-data", "data=akit", f"data.root={root}", "data.train=[2]", "data.test=[13]").returncode == 2


def test_a_sweep_with_a_failed_job_fails_and_names_it(tmp_path, store, sim_root):
    """A job that fails (here a beam pitch a Janus DVL cannot have) does not stop the sweep, but
    the sweep exits non-zero naming it, and its parent run is FAILED with the list as a tag."""
    proc = run_app("-m", *SMALL_SIM, "estimator=ls", "dvl.beam_pitch_deg=20,95", f"hydra.sweep.dir={tmp_path}/sweep",
                   f"tracking.uri={store}", f"tracking.artifact_root={tmp_path}/artifacts", "tracking.experiment=tiny",
                   f"data.root={sim_root}", f"cache_dir={tmp_path}/cache", "figures=false")
    assert proc.returncode == 1 and "1 job(s) failed: job 1 (dvl.beam_pitch_deg=95)" in proc.stderr, proc.stderr
    mlflow.set_tracking_uri(store)
    runs = mlflow.search_runs(experiment_names=["tiny"], output_format="list")
    parent = next(r for r in runs if "mlflow.parentRunId" not in r.data.tags)
    assert parent.info.status == "FAILED" and "beam_pitch_deg must lie in (0, 90)" in parent.data.tags["dvlprob.failed_jobs"]
    assert [r.info.status for r in runs if "mlflow.parentRunId" in r.data.tags] == ["FINISHED"]


def test_a_run_folder_holds_its_run_when_the_config_finished_elsewhere(tmp_path, store, sim_root):
    """The same config in a second folder, its MLflow run gone (a store lost): logged from the first
    folder, whose files its own folder now holds, so the path it prints exists."""
    common = [*SMALL_SIM, f"data.root={sim_root}", f"cache_dir={tmp_path}/cache", "figures=false",
              f"tracking.artifact_root={tmp_path}/artifacts"]
    first = run_app(*common, f"hydra.run.dir={tmp_path}/a", "tracking=off")
    assert first.returncode == 0, first.stderr
    second = run_app(*common, f"hydra.run.dir={tmp_path}/b", f"tracking.uri={store}")
    assert second.returncode == 0, second.stderr
    printed = Path(re.search(r"metrics: (\S+)", second.stdout).group(1))
    assert printed == tmp_path / "b" / "metrics.json" and printed.is_file()
    assert strict_json(printed) == strict_json(tmp_path / "a" / "metrics.json")


@pytest.mark.parametrize("override,key", [
    ("dvl.dead_beams=[1,2,3,4]", "dvl.dead_beams"),
    ("dvl.missing_beam_prob=1.0", "dvl.missing_beam_prob"),
    ("data.test=[]", "data.test is empty"),
    ("dvl.outages=[[1000,30]]", "dvl.outages: [1000, 30] lies outside trajectory"),
    ("data.train=[99]", "data.train: trajectory 99"),
])
def test_a_config_that_cannot_give_a_result_is_an_error_before_any_work(tmp_path, override, key):
    """Before: every RMSE NaN with ``complete: true``, an empty run, a silent no-op, a file-not-found
    that did not name the key. Now exit 2 naming the key, and nothing simulated."""
    proc = run_app(*SMALL_SIM, f"data.root={tmp_path}/sim", "tracking=off", f"hydra.run.dir={tmp_path}/run", override)
    assert proc.returncode == 2 and key in proc.stderr, proc.stderr
    assert not (tmp_path / "sim").exists() and not (tmp_path / "run" / "metrics.json").exists()


def test_an_undefined_metric_is_null_with_its_reason(tmp_path, sim_root):
    """Two dead beams and the velocity update: LS has no velocity on any ping, so the per-ping RMSE
    is undefined: null in metrics.json (valid JSON), with its reason; the filter still navigates
    on the motion constraint and the run is complete."""
    proc = run_app(*SMALL_SIM, f"data.root={sim_root}", "estimator=ls_honest", "dvl.dead_beams=[1,2]", "tracking=off",
                   "figures=false", f"hydra.run.dir={tmp_path}/run", f"cache_dir={tmp_path}/cache")
    assert proc.returncode == 0, proc.stderr
    m = strict_json(tmp_path / "run" / "metrics.json")
    assert m["complete"] and m["trajectories"]["3"]["velocity_rmse"]["x"] is None
    assert m["undefined"]["trajectories/3/velocity_rmse/x"] == "no ping with a velocity estimate and a reference"
    assert m["trajectories"]["3"]["ekf_rmse"]["v_north"] > 0
