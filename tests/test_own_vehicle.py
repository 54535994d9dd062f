"""A vehicle's own logs (issue 29): bags written with rosbags itself (tests/bags.py) from A-KIT and
the simulator, imported (ROS 1, ROS 2 sqlite3, MCAP; vendor DVL types known only from the bag;
FLU/ENU frames; absolute stamps), then run as data=log: against A-KIT's own reader, LS on the
recorded beams at a geometry that is not dvlprob's, calibrate's clock offsets, a mission without
GT navigated; and every bad input an exit 2 that names it."""

import json
import re

import numpy as np
import pytest

from tests.bags import BagSpec, other_geometry, write_bag
from tests.conftest import SMALL_SIM, metric_numbers, run_app
from dvlprob.data import importlog as bag, logfolder
from dvlprob.data.akit import load_trajectory
from dvlprob.dvl import least_squares

#: The tests that share the imported A-KIT bags run in one worker.
SHARED_BAGS = pytest.mark.xdist_group("own_vehicle")
TOPICS = ["--topic", "imu=/imu", "--topic", "dvl=/dvl"]
ORIGIN = ["--origin", "32.86,34.92,0"]
RUN = ["tracking=off", "figures=false", "cache_dir=null"]


@pytest.fixture(scope="session")
def akit_log(akit_root, tmp_path_factory):
    """A-KIT 2 and 12 as MCAP bags (Dvl at another tilt and beam order, an invalid beam on pings 5
    and 7 of 12, a repeated and a swapped IMU message), imported as missions t2 and t12; 2 with its
    first 5 s of IMU only (calibrate, its use, reads GT and the DVL)."""
    folder = tmp_path_factory.mktemp("akit_log")
    out = folder / "log"
    summaries = {}
    for n in (2, 12):
        spec = BagSpec(storage="mcap", invalid_pings=(5, 7) if n == 12 else (), repeats=(10,), swaps=(20,),
                       imu_stop_s=None if n == 12 else 5.0)
        path = write_bag(folder / f"t{n}", load_trajectory(akit_root, n), spec)
        assert bag.main([str(path), "--out", str(out), "--mission", f"t{n}", *TOPICS, "--topic", "gt=/odom",
                         *ORIGIN]) == 0
        summaries[n] = json.loads((out / "missions" / f"t{n}" / "mission.json").read_text())["streams"]
    return out, summaries


@SHARED_BAGS
def test_ls_on_the_logs_own_beams_recovers_the_dvl_velocity(akit_log, akit_root):
    out, summaries = akit_log
    T = np.asarray(logfolder.read_vehicle(out).beam_unit_vectors)
    assert np.abs(T - other_geometry()).max() < 1e-15  # FLU in the bag, FRD in the log
    traj, akit = logfolder.load_mission(out, logfolder.mission_number(out, "t12")), load_trajectory(akit_root, 12)
    v = least_squares(traj.dvl.beams, T).velocity
    assert np.abs(v - akit.dvl.v).max() < 1e-5
    assert np.isnan(traj.dvl.beams).sum() == 2 and np.isnan(traj.dvl.beams[[5, 7], 1]).all()
    assert summaries[12]["dvl"]["invalid_beams"] == 2
    assert summaries[12]["imu"]["repeats"] == 1 and summaries[12]["imu"]["reordered"] == 1
    assert np.array_equal(traj.imu.t, akit.imu.t) or np.abs(traj.imu.t - akit.imu.t).max() < 1e-9  # sorted back
    assert np.abs(traj.imu.acc - akit.imu.acc).max() == 0
    assert np.abs(traj.gt.lat - akit.gt.lat).max() < 1e-12 and np.abs(traj.gt.alt - akit.gt.alt).max() < 1e-6
    assert np.abs(traj.gt.v_ned - akit.gt.v_ned).max() < 1e-12


@SHARED_BAGS
def test_calibrate_on_the_log_finds_akits_clock_offsets(akit_log, tmp_path):
    """calibrate on the imported bags (absolute stamps, ENU GT through pymap3d) and on A-KIT's files:
    the same clock offset and installation."""
    out, _ = akit_log
    fits = []
    for data in (["data=akit", "data.train=[12]", "data.test=[2]"],
                 ["data=log", f"data.root={out}", "data.train=[t12]", "data.test=[t2]"]):
        r = run_app("calibrate", *data, "data.dvl_time_offsets=gt", "data.gt_velocity=track", "cache_dir=null", "--json", str(tmp_path / "c.json"))
        assert r.returncode == 0, r.stderr
        fits.append(json.loads((tmp_path / "c.json").read_text()))
    akit, log = fits
    (d_akit,), (d_log,) = akit["time_offset_s"].values(), log["time_offset_s"].values()
    assert abs(d_akit["value"]) > 0.3 and abs(d_akit["value"] - d_log["value"]) < 1e-4
    for p, x in akit["installation"].items():  # the bag's 1-ns stamps move each by far less than its std
        assert abs(x["value"] - log["installation"][p]["value"]) < 0.1 * x["std"], (p, x, log["installation"][p])


def test_a_run_on_the_exported_log_equals_akit(akit_root, tmp_path):
    """export-log, then data=log with eq. (7) beams: every metric of data=akit to 1e-6 relative."""
    log = tmp_path / "log"
    assert run_app("export-log", "data=akit", "data.train=[2]", "data.test=[12]", "--out", str(log)).returncode == 0
    same = ["data.train=[2]", "data.test=[12]", "data.gt_velocity=track", "data.dvl_time_offsets=gt",
            "data.installation=calibrated", *RUN]
    metrics = []
    for data, folder in ((["data=akit"], "akit"), (["data=log", f"data.root={log}", "data.beams=synthesized"], "log")):
        r = run_app(*data, *same, f"hydra.run.dir={tmp_path / folder}")
        assert r.returncode == 0, r.stderr
        metrics.append(json.loads((tmp_path / folder / "metrics.json").read_text()))

    a, b = dict(metric_numbers(metrics[0])), dict(metric_numbers(metrics[1]))
    assert a.keys() == b.keys() and len(a) > 100
    worst = max(abs(a[k] - b[k]) / max(abs(a[k]), 1e-12) for k in a)
    assert worst < 1e-6, max(a, key=lambda k: abs(a[k] - b[k]) / max(abs(a[k]), 1e-12))


@pytest.fixture(scope="session")
def sim_mission(sim_root):
    """Simulated mission 3 of the small set (60 s) with GT."""
    from dvlprob import config
    from dvlprob.config.registry import composed
    from dvlprob.datasets import resolve_root

    root = resolve_root(config.load(composed([*SMALL_SIM, f"data.root={sim_root}"])).data)
    return load_trajectory(root, 3)


@pytest.mark.parametrize("storage, dvl_type", [("ros1", "waterlinked"), ("sqlite3", "twist")])
def test_other_storages_and_dvl_types(sim_mission, tmp_path, storage, dvl_type):
    path = write_bag(tmp_path / ("m.bag" if storage == "ros1" else "m"), sim_mission,
                     BagSpec(storage=storage, dvl_type=dvl_type, invalid_pings=(3,)))
    units = ";".join(",".join(map(str, r)) for r in other_geometry())
    extra = [f"--beam-unit-vectors={units}"] if dvl_type == "waterlinked" else []
    assert bag.main([str(path), "--out", str(tmp_path / "log"), "--mission", "m", *TOPICS, *extra]) == 0
    traj = logfolder.load_mission(tmp_path / "log", 1)
    assert np.abs(traj.dvl.v - sim_mission.dvl.v).max() < 1e-12
    assert np.abs(traj.imu.gyro - sim_mission.imu.gyro).max() == 0
    if dvl_type == "waterlinked":
        v = least_squares(traj.dvl.beams, np.asarray(logfolder.read_vehicle(tmp_path / "log").beam_unit_vectors)).velocity
        assert np.abs(v - sim_mission.dvl.v).max() < 1e-5 and np.isnan(traj.dvl.beams[3, 1])
    else:
        assert traj.dvl.beams is None and logfolder.read_vehicle(tmp_path / "log").beam_unit_vectors is None
    # a driver that publishes FRD: --frame flips nothing that FRD already is
    assert bag.main([str(path), "--out", str(tmp_path / "frd"), "--mission", "m", *TOPICS, *extra, "--frame",
                     "imu=frd"]) == 0
    frd = logfolder.load_mission(tmp_path / "frd", 1)
    assert np.array_equal(frd.imu.acc * [1, -1, -1], traj.imu.acc)


def test_each_bad_input_exits_2_naming_it(sim_mission, tmp_path, capsys):
    path = write_bag(tmp_path / "m", sim_mission, BagSpec(storage="mcap"))
    out = ["--out", str(tmp_path / "log"), "--mission", "m"]
    cases = {
        "not in": [str(path), *out, "--topic", "imu=/nope", "--topic", "dvl=/dvl"],  # lists the bag's topics
        "is not one dvlprob reads": [str(path), *out, "--topic", "imu=/dvl", "--topic", "dvl=/imu"],
        "--origin": [str(path), *out, *TOPICS, "--topic", "gt=/odom"],
    }
    for expected, args in cases.items():
        assert bag.main(args) == 2
        err = capsys.readouterr().err
        assert expected in err, err
    assert "/odom (nav_msgs/msg/Odometry)" in (bag.main(cases["not in"]), capsys.readouterr().err)[1]
    # a driver's clock reset: the IMU's stamps jump back 30 s
    reset = write_bag(tmp_path / "reset", sim_mission, BagSpec(storage="mcap", stamp_shift=(3000, -30.0)))
    assert bag.main([str(reset), *out, *TOPICS]) == 2
    assert "clock jumps back" in capsys.readouterr().err
    # a truncated bag
    data = next(path.glob("*.mcap"))
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    assert bag.main([str(path), *out, *TOPICS]) == 2
    assert "truncated" in capsys.readouterr().err


def test_a_mission_without_gt_is_navigated(sim_root, sim_mission, tmp_path):
    """The same simulated mission imported with and without GT (its IMU's orientation, depth and
    fixes in the bag): navigated, not scored, to within 1 m of the run with GT; the solution as CSV
    and GeoJSON."""
    path = write_bag(tmp_path / "m", sim_mission, BagSpec(storage="mcap", streams=("gt", "depth", "fix"), orientation=True))
    log = tmp_path / "log"
    common = [str(path), "--out", str(log), *TOPICS, "--topic", "depth=/pressure", "--topic", "fix=/fix", *ORIGIN]
    assert bag.main([*common, "--mission", "with_gt", "--topic", "gt=/odom"]) == 0
    assert bag.main([*common, "--mission", "no_gt"]) == 0
    finals = {}
    for mission, other in (("with_gt", "no_gt"), ("no_gt", "with_gt")):  # LS trains nothing: either trains
        r = run_app("data=log", f"data.root={log}", f"data.train=[{other}]", f"data.test=[{mission}]",
                    "estimator=ls_honest", *RUN, f"hydra.run.dir={tmp_path / mission}")
        assert r.returncode == 0, r.stderr
        m = json.loads((tmp_path / mission / "metrics.json").read_text())["trajectories"]
        (n, result), = m.items()
        finals[mission] = result
        ekf = tmp_path / mission / f"ekf_{n}.csv"
        assert ekf.is_file() and (tmp_path / mission / f"ekf_{n}.geojson").is_file()
    assert finals["no_gt"]["scored"] is False and "without GT" in finals["no_gt"]["reason"]
    assert "ekf_rmse" not in finals["no_gt"] and "ekf_rmse" in finals["with_gt"]
    import pandas as pd

    from dvlprob.earth import ned_displacement

    a = pd.read_csv(tmp_path / "with_gt" / "ekf_with_gt.csv").iloc[-1]
    b = pd.read_csv(tmp_path / "no_gt" / "ekf_no_gt.csv").iloc[-1]
    d = ned_displacement(a.lat, a.lon, a.alt, np.array([b.lat]), np.array([b.lon]), np.array([b.alt]))
    assert np.linalg.norm(d[0, :2]) < 1.0
    track = json.loads((tmp_path / "no_gt" / "ekf_no_gt.geojson").read_text())
    assert track["geometry"]["type"] == "LineString" and len(track["geometry"]["coordinates"]) > 10


def test_static_alignment_without_an_imu_orientation(sim_mission, tmp_path):
    """An IMU that gives no orientation: roll and pitch from the specific force over the first 10 s
    (the simulated mission's straight, level lead-in), the heading from data.start_heading_deg;
    without it the run exits 2 naming the key. The start attitude against the simulator's truth."""
    from dvlprob.nav.mission import start_without_gt

    path = write_bag(tmp_path / "m", sim_mission, BagSpec(storage="mcap", streams=("gt", "fix")))
    log = tmp_path / "log"
    assert bag.main([str(path), "--out", str(log), "--mission", "m", *TOPICS, "--topic", "fix=/fix"]) == 0
    traj = logfolder.load_mission(log, 1)
    assert traj.imu.euler is None
    yaw = float(np.rad2deg(sim_mission.gt.euler[0, 2]))
    start = start_without_gt(traj, heading_deg=yaw)
    truth = sim_mission.gt.euler[0]
    from dvlprob.rotations import dcm_to_euler

    assert np.abs(dcm_to_euler(start.C[None])[0, :2] - truth[:2]).max() < np.deg2rad(0.05)  # navigation-grade IMU
    assert np.linalg.norm(start.v - sim_mission.gt.v_ned[0]) < 0.01
    assert bag.main([str(path), "--out", str(log), "--mission", "m2", *TOPICS, "--topic", "fix=/fix"]) == 0
    run = ["data=log", f"data.root={log}", "data.train=[m]", "data.test=[m2]", "estimator=ls_honest", *RUN]
    r = run_app(*run, f"hydra.run.dir={tmp_path / 'no_heading'}")
    assert r.returncode == 2 and "data.start_heading_deg" in r.stderr
    r = run_app(*run, f"data.start_heading_deg={yaw}", f"hydra.run.dir={tmp_path / 'aligned'}")
    assert r.returncode == 0, r.stderr


def test_the_mcap_walk_gives_rosbags_own_messages(sim_mission, tmp_path):
    """dvlprob.data.mcap against rosbags' reader on the same MCAP bag: the same bytes per topic, in order."""
    from rosbags.highlevel import AnyReader

    from dvlprob.data import mcap

    path = write_bag(tmp_path / "m", sim_mission, BagSpec(storage="mcap", streams=("gt", "fix")))
    ours = mcap.raw_messages(path, {"/imu", "/dvl", "/odom", "/fix"})
    with AnyReader([path]) as reader:
        theirs = {t: [] for t in ours}
        for c, _, data in reader.messages():
            theirs[c.topic].append(bytes(data))
    assert {t: [bytes(m) for m in v] for t, v in ours.items()} == theirs and len(theirs["/imu"]) == 6000


def test_the_simulator_records_eq7_beams(sim_root):
    """data=sim with data.beams=recorded: the simulated DVL's own beams carry eq. (7)'s error (a
    common beam bias b reads as b / cos(20 deg) on LS's z, noise 0.02 per beam), in a simulated set
    of its own; the default set records none."""
    from dvlprob import config
    from dvlprob.config.registry import composed
    from dvlprob.datasets import resolve_root
    from dvlprob.dvl import janus_matrix

    cfg = config.load(composed([*SMALL_SIM, f"data.root={sim_root}", "data.beams=recorded", "dvl.bias=0.05"]))
    root = resolve_root(cfg.data)
    traj = load_trajectory(root, 1)
    error = least_squares(traj.dvl.beams, janus_matrix()).velocity - traj.dvl.v
    se = 0.02 / np.sqrt(len(error))  # LS's z noise std is 0.02 / (2 cos 20 deg) per ping; x, y's 0.02 / (2 sin 20 deg)
    assert abs(error[:, 2].mean() - 0.05 / np.cos(np.deg2rad(20))) < 3 * se
    assert np.abs(error[:, :2].mean(0)).max() < 3 * 0.02 / (2 * np.sin(np.deg2rad(20))) / np.sqrt(len(error))
    default = resolve_root(config.load(composed([*SMALL_SIM, f"data.root={sim_root}"])).data)
    assert default != root and load_trajectory(default, 1).dvl.beams is None


def test_training_missions_without_gt_train_on_the_smoothers_labels(sim_root, tmp_path):
    """Simulated missions 1 and 2 without GT (their IMU's orientation, depth and fixes) label
    themselves through the smoother from their first fix; LS with a fitted correction (ls_corrected) trains on those labels and
    is scored on mission 3, which has GT. The recorded beams are exact (the bag's T v), so the
    learned model's per-ping error is the labels' alone."""
    from dvlprob import config
    from dvlprob.config.registry import composed
    from dvlprob.datasets import resolve_root

    root = resolve_root(config.load(composed([*SMALL_SIM, f"data.root={sim_root}"])).data)
    log = tmp_path / "log"
    for n in (1, 2, 3):
        path = write_bag(tmp_path / f"m{n}", load_trajectory(root, n),
                         BagSpec(storage="mcap", streams=("gt", "depth", "fix"), orientation=True))
        gt = ["--topic", "gt=/odom"] if n == 3 else []
        assert bag.main([str(path), "--out", str(log), "--mission", f"m{n}", *TOPICS, "--topic", "depth=/pressure",
                         "--topic", "fix=/fix", *ORIGIN, *gt]) == 0
    r = run_app("data=log", f"data.root={log}", "data.truth=smoothed", "data.train=[m1,m2]", "data.test=[m3]",
                "estimator=ls_corrected", *RUN, f"hydra.run.dir={tmp_path / 'run'}")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["labels"]["pings"] == 2 * 59 and "no GT" in m["labels"]["reason"]  # each mission's first epoch is its start
    result = m["trajectories"]["m3"]
    assert result["velocity_rmse"]["norm"] < 0.01 and "ekf_rmse" in result


#: A-KIT's missions as a vehicle's bags, and the split both runs use: the training missions and the
#: test one, imported in that order: 2 is number 1 and 12 number 2, so that no name is its
#: import number.
AKIT_SPLIT = {"train": (2,), "test": (12,)}
#: How far a number of A-KIT's missions imported as bags may be from A-KIT's own: A-KIT's clocks
#: run at 99.9975 Hz, whose stamps a bag's nanoseconds round by up to 5e-10 s. Measured, relative:
#: the run 5.5e-9 (GT's velocity-on-track scale), calibrate 9.1e-10, check-data 2.7e-9, labels 3.9e-9.
STAMP_TOLERANCE = 1e-8
#: What check-data says only of a log: its DVL's own beam geometry and reported covariance, which
#: A-KIT's files do not hold.
LOGS_OWN_DVL = {"beam_noise_mps", "covariance/implied_std_mps", "covariance/ratio", "covariance/reported_std_mps",
                "geometry/azimuth_deg", "geometry/norm", "geometry/residual_mps", "geometry/tilt_deg",
                "ls_vs_reported_mps/median", "ls_vs_reported_mps/rms"}


@pytest.fixture(scope="session")
def akit_bags(akit_root, tmp_path_factory):
    """A-KIT 2 and 12 as MCAP bags at A-KIT's own beam geometry (eqs. (4)-(6)) with GT, imported
    in that order as missions named 2 and 12 (import numbers 1 and 2)."""
    from dvlprob.dvl import janus_matrix

    folder = tmp_path_factory.mktemp("akit_bags")
    out = folder / "log"
    for n in (*AKIT_SPLIT["train"], *AKIT_SPLIT["test"]):
        path = write_bag(folder / f"t{n}", load_trajectory(akit_root, n), BagSpec(T=janus_matrix(), streams=("gt",)))
        assert bag.main([str(path), "--out", str(out), "--mission", str(n), *TOPICS, "--topic", "gt=/odom",
                         *ORIGIN]) == 0
    return out


@pytest.mark.slow
@SHARED_BAGS
def test_akits_missions_as_bags_give_akits_numbers_under_their_names(akit_bags, akit_root, tmp_path):
    """The run, calibrate, check-data and labels on A-KIT's missions imported as bags (data=log,
    eq. (7) beams) and on A-KIT itself (data=akit): the same keys, the missions' names, and every
    number the same to 1e-9 relative, or as far as a ROS stamp's nanoseconds allow (A-KIT's
    clocks run at 99.9975 Hz, which 1-ns stamps round by up to 5e-10 s)."""
    split = [f"data.train=[{','.join(map(str, AKIT_SPLIT['train']))}]", f"data.test=[{AKIT_SPLIT['test'][0]}]"]
    same = [*split, "data.gt_velocity=track", "data.dvl_time_offsets=gt", "data.installation=calibrated"]
    sources = {"akit": ["data=akit", f"data.root={akit_root}"],
               "log": ["data=log", f"data.root={akit_bags}", "data.beams=synthesized"]}
    outputs = {}
    for name, data in sources.items():
        cache = f"cache_dir={tmp_path / f'cache_{name}'}"  # the source's one calibration, fitted once
        r = run_app(*data, *same, "estimator=ls_honest", "tracking=off", "figures=false", cache,
                    f"hydra.run.dir={tmp_path / name}")
        assert r.returncode == 0, r.stderr
        outputs[name] = {"run": json.loads((tmp_path / name / "metrics.json").read_text())}
        for command in ("calibrate", "check-data", "labels"):
            out = tmp_path / f"{name}_{command}.json"
            r = run_app(command, *data, *same, cache, "--json", str(out))
            assert r.returncode in (0, 4), r.stderr
            outputs[name][command] = json.loads(out.read_text())
    for what, akit in outputs["akit"].items():
        a, b = dict(metric_numbers(akit)), dict(metric_numbers(outputs["log"][what]))
        extra = {re.sub(r"\[\d+\]", "", k).split("/dvl/")[-1] for k in set(b) - set(a)}
        assert set(a) <= set(b) and extra <= LOGS_OWN_DVL, (what, set(a) - set(b), extra - LOGS_OWN_DVL)
        worst = max(a, key=lambda k: abs(a[k] - b[k]) / max(abs(a[k]), abs(b[k]), 1e-300))
        assert abs(a[worst] - b[worst]) <= STAMP_TOLERANCE * abs(a[worst]), (what, worst, a[worst], b[worst])
    log = outputs["log"]
    assert set(log["check-data"]["trajectories"]) == {"2", "12"}
    for fit in ("time_offset_s", "rejected_epochs", "installation_test"):
        assert set(log["calibrate"][fit]) == {"2"}, fit
    assert set(log["labels"]["trajectories"]) == {"2"}
    assert log["calibrate"]["trajectories"] == outputs["akit"]["calibrate"]["trajectories"] == [2]
