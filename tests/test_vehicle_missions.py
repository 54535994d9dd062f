"""A vehicle's missions in one log folder (issue 41): rates measured per mission (they jitter), names
that win over import numbers and name every output, a mission without GT that starts from its one
surface fix, and a mission recorded in two bags that gives the run of the same mission in one."""

import json

import numpy as np
import pandas as pd
import pytest

from tests.bags import BagSpec, write_bag
from tests.conftest import SMALL_SIM, metric_numbers, run_app
from dvlprob.data import importlog, logfolder
from dvlprob.data.akit import load_trajectory

TOPICS = ["--topic", "imu=/imu", "--topic", "dvl=/dvl"]
RUN = ["tracking=off", "figures=false", "cache_dir=null", "estimator=ls_honest"]


def sim(sim_root, n: int):
    from dvlprob import config
    from dvlprob.config.registry import composed
    from dvlprob.datasets import resolve_root

    return load_trajectory(resolve_root(config.load(composed([*SMALL_SIM, f"data.root={sim_root}"])).data), n)


def test_missions_with_jittered_rates_share_a_folder_and_come_out_by_name(sim_root, tmp_path):
    """Three missions whose clocks run 2e-5, -3e-5 and 4.7e-5 fast import into one folder (the
    rates are each mission's); the mission named 2 (import number 1) and the one named 10 (number
    2) are data.train=[2] and data.test=[10]: by number, [2] would be the mission named 10. Mission
    survey has no GT and one fix, before the dive: it starts there and is navigated."""
    log = tmp_path / "log"
    specs = {"2": (1, 1 + 2e-5, ("gt",), []), "10": (3, 1 - 3e-5, ("gt",), ["--topic", "gt=/odom"]),
             "survey": (2, 1 + 4.7e-5, ("gt", "depth", "fix"), ["--topic", "depth=/pressure", "--topic", "fix=/fix"])}
    for name, (n, scale, streams, extra) in specs.items():
        gt = ["--topic", "gt=/odom"] if name == "2" else []
        path = write_bag(tmp_path / name, sim(sim_root, n), BagSpec(storage="mcap", streams=streams, orientation=True,
                                                                    fix_every=1000, time_scale=scale))
        assert importlog.main([str(path), "--out", str(log), "--mission", name, *TOPICS, *gt, *extra,
                               "--origin", "32.86,34.92,0"]) == 0
    vehicle = json.loads((log / "vehicle.json").read_text())
    assert vehicle["version"] == 2 and "imu_rate_hz" not in vehicle and "origin" not in vehicle
    rates = {name: logfolder.mission_info(log, logfolder.mission_number(log, name))["rates"]["imu"] for name in specs}
    assert len(set(rates.values())) == 3 and all(abs(r - 100.0) < 0.01 for r in rates.values())
    assert logfolder.missions(log) == {"10": 2, "2": 1, "survey": 3}
    assert len(pd.read_parquet(log / "missions" / "survey" / "fix.parquet")) == 1
    r = run_app("data=log", f"data.root={log}", "data.train=[2]", "data.test=[10,survey]", *RUN,
                f"hydra.run.dir={tmp_path / 'run'}")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())["trajectories"]
    assert set(m) == {"10", "survey"} and "ekf_rmse" in m["10"] and m["survey"]["scored"] is False
    for f in ("ekf_10.csv", "pings_10.csv", "R_10.csv", "ekf_survey.csv", "ekf_survey.geojson"):
        assert (tmp_path / "run" / f).is_file(), f
    truth = sim(sim_root, 2).gt
    first = pd.read_csv(tmp_path / "run" / "ekf_survey.csv").iloc[0]
    assert abs(first.lat - truth.lat[0]) < 1e-6  # at its one fix (GT's first epoch), within ~6 m of it
    assert "10 " in r.stdout and "survey" in r.stdout


@pytest.mark.parametrize("split", ["overlap", "processes"])
def test_a_mission_split_over_two_bags_runs_as_the_same_mission_in_one(sim_root, tmp_path, split):
    """``overlap``: the IMU and the first 35 s of DVL and GT in one bag, the DVL and GT from 25 s on
    in the other (10 s recorded by both); ``processes``: the IMU in one bag, the DVL and GT in the
    other. The same tables and the same metrics.json as from one bag."""
    mission, train = sim(sim_root, 3), sim(sim_root, 1)
    whole = write_bag(tmp_path / "whole", mission, BagSpec(storage="mcap"))
    window, repeats = ((0.0, 35.0), (25.0, 1e9)) if split == "overlap" else ((0.0, 0.0), (0.0, 1e9)), \
        (10 if split == "overlap" else 0)
    first = write_bag(tmp_path / "first.bag", mission, BagSpec(storage="ros1", window=window[0]))
    second = write_bag(tmp_path / "second", mission, BagSpec(storage="sqlite3", imu=False, window=window[1]))
    other = write_bag(tmp_path / "train", train, BagSpec(storage="mcap"))
    metrics = []
    for folder, bags in (("one", [whole]), ("two", [first, second])):
        log = tmp_path / folder
        assert importlog.main([str(other), "--out", str(log), "--mission", "t", *TOPICS, "--topic", "gt=/odom",
                               "--origin", "32.86,34.92,0"]) == 0
        assert importlog.main([*map(str, bags), "--out", str(log), "--mission", "m", *TOPICS, "--topic", "gt=/odom",
                               "--origin", "32.86,34.92,0"]) == 0
        r = run_app("data=log", f"data.root={log}", "data.train=[t]", "data.test=[m]", *RUN,
                    f"hydra.run.dir={tmp_path / ('run_' + folder)}")
        assert r.returncode == 0, r.stderr
        metrics.append(json.loads((tmp_path / f"run_{folder}" / "metrics.json").read_text())["trajectories"])
    streams = json.loads((tmp_path / "two" / "missions" / "m" / "mission.json").read_text())["streams"]
    assert streams["imu"]["bags"] == [str(first)]
    assert streams["dvl"]["bags"] == ([str(first), str(second)] if split == "overlap" else [str(second)])
    assert streams["dvl"]["repeats"] == repeats and streams["dvl"]["count"] == len(mission.dvl.t)
    for stream in ("imu", "dvl", "gt"):
        a, b = (pd.read_parquet(tmp_path / f / "missions" / "m" / f"{stream}.parquet") for f in ("one", "two"))
        pd.testing.assert_frame_equal(a, b)
    assert metrics[0] == metrics[1] and np.isfinite(metrics[0]["m"]["ekf_rmse"]["v_north"])


def test_a_dvl_only_mission_is_checked_not_navigated_and_a_version_1_folder_still_reads(sim_root, tmp_path):
    """A bag with the DVL alone imports as a mission that check-data reports on; a run that would
    navigate it exits 2 naming the mission and the stream it lacks. A folder of layout version 1
    (the rates and origin in vehicle.json) reads as before, and the next import writes version 2."""
    log = tmp_path / "log"
    train = write_bag(tmp_path / "t", sim(sim_root, 1), BagSpec(storage="mcap"))
    dvl_only = write_bag(tmp_path / "d", sim(sim_root, 2), BagSpec(storage="mcap", imu=False))
    assert importlog.main([str(train), "--out", str(log), "--mission", "t", *TOPICS]) == 0
    assert importlog.main([str(dvl_only), "--out", str(log), "--mission", "dvl_only", "--topic", "dvl=/dvl"]) == 0
    r = run_app("data=log", f"data.root={log}", "data.train=[t]", "data.test=[dvl_only]", *RUN,
                f"hydra.run.dir={tmp_path / 'run'}")
    assert r.returncode == 2 and "data.test: mission dvl_only has no IMU stream" in r.stderr, r.stderr
    r = run_app("check-data", "data=log", f"data.root={log}", "data.train=[t]", "data.test=[dvl_only]", "cache_dir=null",
                "--json", str(tmp_path / "c.json"), "--warn-only")
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "c.json").read_text())["trajectories"]
    assert report["dvl_only"]["dvl"]["pings"] == len(sim(sim_root, 2).dvl.t) and "dvl_gt_rms_raw" not in report["dvl_only"]
    # version 1: the rates and origin in vehicle.json, none in mission.json
    tree = json.loads((log / "vehicle.json").read_text())
    tree.update(version=1, imu_rate_hz=100.0, dvl_rate_hz=1.0, origin=None)
    (log / "vehicle.json").write_text(json.dumps(tree))
    for name in ("t", "dvl_only"):
        path = log / "missions" / name / "mission.json"
        mission = json.loads(path.read_text())
        del mission["rates"], mission["origin"]
        path.write_text(json.dumps(mission))
    traj = logfolder.load_mission(log, logfolder.mission_number(log, "t"))
    assert logfolder.mission_info(log, 1)["rates"] == {"imu": 100.0, "dvl": 1.0} and len(traj.imu.t) == 6000
    assert importlog.main([str(train), "--out", str(log), "--mission", "t2", *TOPICS]) == 0
    assert json.loads((log / "vehicle.json").read_text())["version"] == 2
    assert json.loads((log / "missions" / "t" / "mission.json").read_text())["rates"] == {"imu": 100.0, "dvl": 1.0}


def test_a_mission_without_gt_starts_at_its_fix_carried_to_its_first_epoch(sim_root):
    """Issue 48: a mission without GT whose one fix is taken 1 s before the first epoch its IMU
    covers (the IMU starts a second late). Started at the fix as it was (the fix's position at the
    epoch's time) it begins 1 s of travel behind the vehicle and keeps that offset; carried by the
    DVL's velocity over the second, it starts within 0.1 m of GT there and ends within 0.5 m of the
    same mission started from GT, with the same aiding."""
    import dataclasses

    from dvlprob.build import filter_setup
    from dvlprob.config import EKFConfig
    from dvlprob.data.trajectory import Depth, IMUData, PositionFixes
    from dvlprob.dvl import janus_matrix, ls_covariance
    from dvlprob.earth import geodetic_offset, ned_displacement
    from dvlprob.nav import aiding
    from dvlprob.nav.ins import NavState, first_epoch
    from dvlprob.nav.measurements import DVLMount, velocity_updates
    from dvlprob.nav.mission import carry, navigate, start_without_gt

    full = sim(sim_root, 3)
    g = full.gt
    late = full.imu.t >= g.t[1]  # the IMU from GT's second epoch on: the first epoch it covers is ~1 s after the fix
    imu = IMUData(full.imu.t[late], full.imu.acc[late], full.imu.gyro[late])
    with_gt = dataclasses.replace(full, imu=imu)
    i0 = first_epoch(imu, g)
    assert i0 == 1 and 0.9 < g.t[i0] - g.t[0] < 1.1
    speed = float(np.linalg.norm(g.v_ned[0]))
    assert speed > 1.5  # 1 s behind is more than 1.5 m behind
    no_gt = dataclasses.replace(
        with_gt, gt=None, imu=dataclasses.replace(imu, euler=g.at(np.clip(imu.t, g.t[0], g.t[-1])).euler),
        depth=Depth(g.t, -g.alt), fixes=PositionFixes(g.t[:1], g.lat[:1], g.lon[:1], g.alt[:1], np.array([2.0])))

    truth = NavState.from_ground_truth(g, i0)
    start = start_without_gt(no_gt)
    offset = lambda a, b: ned_displacement(a[0], a[1], a[2], np.array([b[0]]), np.array([b[1]]), np.array([b[2]]))[0]  # noqa: E731
    assert start.t == truth.t
    assert np.linalg.norm(offset(truth.pos, start.pos)[:2]) < 0.1
    # the fix's own position at the epoch, as before issue 48
    as_was = start.pos - geodetic_offset(start.pos, carry(no_gt, float(g.t[0]), start.t, start.C, np.eye(3)))
    assert np.linalg.norm(offset(truth.pos, as_was)[:2]) > 0.9 * speed * (g.t[i0] - g.t[0])

    setup = filter_setup(EKFConfig(aiding=["depth", "position_fix"]))
    R = ls_covariance(np.ones((len(full.dvl.v), 4)), janus_matrix(), 0.02)
    measurements = velocity_updates(full.dvl.v, R, DVLMount())
    aids = aiding.recorded(no_gt, setup.aiding)
    finals = {}
    for name, s in (("gt", truth), ("carried", start), ("as_was", dataclasses.replace(start, pos=as_was))):
        res, _ = navigate(no_gt, measurements, setup, aids, s)
        finals[name] = res.pos[-1]
    assert np.linalg.norm(offset(finals["gt"], finals["carried"])[:2]) < 0.5
    assert np.linalg.norm(offset(finals["gt"], finals["as_was"])[:2]) > 1.0


def test_the_same_bags_imported_in_another_order_give_the_same_numbers_to_the_bit(sim_root, tmp_path):
    """Missions 1, 2 and 3 as bags named by their numbers, imported 1, 2, 3 into one folder and 3,
    1, 2 into another: with eq. (7) beams and simulated aiding drawn from each mission's name, not
    its import number, every metric is the same to the bit, under the same names."""
    bags = {n: write_bag(tmp_path / f"m{n}", sim(sim_root, n), BagSpec(storage="mcap")) for n in (1, 2, 3)}
    metrics = []
    for order in ((1, 2, 3), (3, 1, 2)):
        log = tmp_path / "".join(map(str, order))
        for n in order:
            assert importlog.main([str(bags[n]), "--out", str(log), "--mission", str(n), *TOPICS, "--topic",
                                   "gt=/odom", "--origin", "32.86,34.92,0"]) == 0
        assert logfolder.missions(log)["3"] == order.index(3) + 1
        out = tmp_path / f"run{log.name}"
        r = run_app("data=log", f"data.root={log}", "data.beams=synthesized", "data.train=[1,2]", "data.test=[3]",
                    "ekf.aiding=[depth,position_fix]", *RUN, f"hydra.run.dir={out}")
        assert r.returncode == 0, r.stderr
        metrics.append(json.loads((out / "metrics.json").read_text()))
    a, b = (dict(metric_numbers(m)) for m in metrics)
    assert a == b and len(a) > 50 and "/trajectories/3/position_rmse_m" in a
