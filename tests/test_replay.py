"""``python -m dvlprob replay`` end to end on an exported log mission: its solution equals the run's
(``ekf_<name>.csv``), its summary is printed, ``--bag`` writes an MCAP bag that rosbags reads back,
and Ctrl-C keeps the solution so far and exits 130 (the process is the point there: a real SIGINT)."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from tests.conftest import ROOT, SMALL_SIM, run_app


@pytest.fixture(scope="module")
def log_mission(tmp_path_factory):
    """The small simulator's missions exported as a vehicle's log folder, and the run's solution on
    its test mission."""
    base = tmp_path_factory.mktemp("replay")
    folder = base / "log"
    r = run_app("export-log", *SMALL_SIM, f"data.root={base / 'sim'}", "--out", str(folder))
    assert r.returncode == 0, r.stderr
    overrides = ["data=log", f"data.root={folder}", "data.train=[1,2]", "data.test=[3]", "estimator=ls_honest",
                 "tracking=off", "figures=false", f"cache_dir={base / 'cache'}"]
    r = run_app(*overrides, "hydra.mode=RUN", f"hydra.run.dir={base / 'run'}")
    assert r.returncode == 0, r.stderr
    return base, overrides, pd.read_csv(base / "run" / "ekf_3.csv")


def test_replay_gives_the_runs_solution_and_a_summary(log_mission):
    base, overrides, run = log_mission
    r = run_app("replay", *overrides, "--out", str(base / "replay"), "--bag", str(base / "bag"))
    assert r.returncode == 0, r.stderr
    assert "per-ping latency p50" in r.stdout and "late 0" in r.stdout
    got = pd.read_csv(base / "replay" / "replay_3.csv")
    assert len(got) == len(run) > 30
    np.testing.assert_allclose(got["t"], run["t"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.deg2rad(got[["lat_deg", "lon_deg"]].to_numpy()) * 6.4e6,
                               run[["lat", "lon"]].to_numpy() * 6.4e6, rtol=0, atol=1e-6)  # metres
    np.testing.assert_allclose(got[["v_north", "v_east", "v_down"]], run[["v_north", "v_east", "v_down"]], rtol=0,
                               atol=1e-9)  # per-ping LS differs from batched by 1e-16
    track = json.loads((base / "replay" / "replay_3.geojson").read_text())
    assert len(track["geometry"]["coordinates"]) == len(run)

    from rosbags.highlevel import AnyReader

    with AnyReader([base / "bag"]) as reader:
        odom = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                if c.topic == "/dvlprob/odometry"]
        fixes = [c for c, _, _ in reader.messages() if c.topic == "/dvlprob/fix"]
    assert len(odom) == len(fixes) == len(run)
    last = odom[-1].twist.twist.linear  # ENU: x east, y north, z up
    np.testing.assert_allclose([last.x, last.y, -last.z], run[["v_east", "v_north", "v_down"]].iloc[-1], atol=1e-9)
    q = odom[0].pose.pose.orientation
    assert abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1.0) < 1e-9


def test_ctrl_c_keeps_the_solution_and_exits_130(log_mission):
    base, overrides, run = log_mission
    out = base / "interrupted"
    env = {**os.environ, "CI": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "dvlprob", "replay", *overrides, "--out", str(out), "--speed", "20"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    solution = out / "replay_3.csv"
    deadline = time.time() + 120
    while time.time() < deadline and (not solution.is_file() or len(solution.read_text().splitlines()) < 5):
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    kept = pd.read_csv(solution)
    assert 3 <= len(kept) < len(run)
    np.testing.assert_allclose(kept["v_north"], run["v_north"][: len(kept)], rtol=0, atol=1e-9)


def test_replay_with_a_delay_window_and_the_fixed_lag_smoother_gives_the_runs_smoothed_solution(log_mission):
    """``ekf.smoother=rts nav.smoother_lag_s=20``: the run's smoothed solution (``smoothed_3.csv``,
    the fixed-lag smoother over its epochs) is what the replay writes as the navigator goes
    (``replay_3_smoothed.csv``), with ``nav.max_delay_s=0.5`` holding samples half a second (a log's
    samples come in order: the same solution)."""
    base, overrides, _ = log_mission
    lagged = [*overrides, "ekf.smoother=rts", "nav.smoother_lag_s=20"]
    r = run_app(*lagged, "hydra.mode=RUN", f"hydra.run.dir={base / 'lag_run'}")
    assert r.returncode == 0, r.stderr
    run = pd.read_csv(base / "lag_run" / "smoothed_3.csv")
    whole = pd.read_csv(base / "run" / "ekf_3.csv")
    r = run_app("replay", *lagged, "nav.max_delay_s=0.5", "--out", str(base / "lag_replay"))
    assert r.returncode == 0, r.stderr
    got = pd.read_csv(base / "lag_replay" / "replay_3_smoothed.csv")
    assert len(got) == len(run) == len(whole) > 30
    np.testing.assert_allclose(got[["v_north", "v_east", "v_down"]], run[["v_north", "v_east", "v_down"]], rtol=0,
                               atol=1e-9)
    assert np.abs(got["v_north"] - whole["v_north"]).max() > 1e-6  # smoothed, not the filter's


def test_the_replays_bag_lies_over_the_vehicles_own_and_its_progress_moves(sim_root, tmp_path):
    """Issue 48: a vehicle's MCAP bag (absolute stamps, GT odometry of base_link in odom, ENU at its
    origin) imported, then replayed with --bag: every solution message is stamped on the vehicle's
    own clock (a stamp of its GT odometry at the same epoch), names the vehicle's frames (one tree:
    odom, base_link) and lies where the vehicle's own odometry is in the same ENU frame. The
    progress bar counts mission seconds as it goes, to the mission's end."""
    import re

    from rosbags.highlevel import AnyReader

    from tests.bags import BODY_FRAME, START_NS, WORLD_FRAME, BagSpec, write_bag
    from tests.test_vehicle_missions import TOPICS, sim
    from dvlprob.data import importlog

    log = tmp_path / "log"
    vehicle = {}
    for name, n in (("t", 1), ("m", 3)):
        vehicle[name] = write_bag(tmp_path / name, sim(sim_root, n), BagSpec(storage="mcap", streams=("gt",)))
        assert importlog.main([str(vehicle[name]), "--out", str(log), "--mission", name, *TOPICS, "--topic", "gt=/odom",
                               "--origin", "32.86,34.92,0"]) == 0
    r = run_app("replay", "data=log", f"data.root={log}", "data.train=[t]", "data.test=[m]", "estimator=ls_honest",
                "tracking=off", "figures=false", "cache_dir=null", "--out", str(tmp_path / "replay"),
                "--bag", str(tmp_path / "bag"), "--speed", "30")
    assert r.returncode == 0, r.stderr
    counts = [int(a) for a, b in re.findall(r"replay m:.*?\| *(\d+)/(\d+) ", r.stderr)]
    assert counts[-1] == 60 and any(0 < c < 60 for c in counts), r.stderr[-2000:]

    def messages(bag, topic):
        with AnyReader([bag]) as reader:
            return [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages() if c.topic == topic]

    ours, theirs = messages(tmp_path / "bag", "/dvlprob/odometry"), messages(vehicle["m"], "/odom")
    fixes = messages(tmp_path / "bag", "/dvlprob/fix")
    ns = lambda m: m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec  # noqa: E731
    by_stamp = {ns(m): m for m in theirs}
    assert len(ours) == len(fixes) > 50 and all(ns(m) in by_stamp for m in ours)
    assert ns(ours[0]) > START_NS and [ns(f) for f in fixes] == [ns(m) for m in ours]
    assert {(m.header.frame_id, m.child_frame_id) for m in ours} == {(WORLD_FRAME, BODY_FRAME)}
    assert {f.header.frame_id for f in fixes} == {BODY_FRAME}
    p = lambda m: np.array([m.pose.pose.position.x, m.pose.pose.position.y])  # noqa: E731
    offset = max(np.linalg.norm(p(m) - p(by_stamp[ns(m)])) for m in ours)
    assert offset < 2.0  # LS and the INS over 60 s, in the vehicle's own ENU frame (not metres from our first epoch)
    assert np.linalg.norm(p(theirs[0])) > 0 or np.linalg.norm(p(ours[-1])) > 10.0
