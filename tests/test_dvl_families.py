"""Real vehicles' DVL logs (issue 41): every DVL message family in ROS 1 and ROS 2, written with
rosbags from the family's own definitions (tests/dvl_families.py), imports by its fields with its
validity conventions, and LS on the imported beams gives the family's velocity at its own geometry;
a Water Linked A50-like DVL with no unit vectors gets its geometry fitted and its noise measured by
check-data; its JSON reports are joined; a vendor type is mapped with --field; every problem is
listed at once."""

import json

import numpy as np
import pytest

from tests.conftest import run_app
from tests.dvl_families import FAMILIES, WITH_BEAMS, WITH_UNITS, write_dvl_bag
from dvlprob.data import importlog, logfolder
from dvlprob.dvl import least_squares
from dvlprob.dvl_report import angle_deg, unit

#: A Water Linked A50's beams: 22.5 deg from its axis at azimuths 135, -135, -45, 45 deg, in that order.
A50 = np.stack([unit(np.deg2rad(22.5), np.deg2rad(a)) for a in (135.0, -135.0, -45.0, 45.0)])
BAD_BEAMS = {3: 1, 8: 2}  # ping: beam (0-based)
BAD_VELOCITY = {5}


def motion(pings: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Stamps [s] at 1 Hz and FRD velocities of a vehicle that surveys, turns and heaves."""
    rng = np.random.default_rng(seed)
    t = np.arange(pings, dtype=float)
    heading = np.cumsum(rng.normal(0, 0.3, pings))
    speed = 1.0 + 0.4 * np.sin(t / 17.0)
    v = np.column_stack([speed * np.cos(heading), speed * np.sin(heading), 0.1 * np.sin(t / 5.0)])
    return t, v


def imported(tmp_path, name: str, *args: str) -> tuple[int, str]:
    return importlog.main([*args, "--out", str(tmp_path / "log"), "--mission", name]), name


#: Every family in ROS 1 and ROS 2 (each Water Linked driver is for one of them).
CASES = [(f, ros1) for f in sorted(FAMILIES) for ros1 in (True, False)
         if not (f == "waterlinked_ros1" and not ros1) and not (f == "waterlinked_ros2" and ros1)]


@pytest.mark.parametrize("family, ros1", CASES, ids=[f"{f}-{'ros1' if r else 'ros2'}" for f, r in CASES])
def test_each_dvl_family_imports_by_its_fields_with_its_validity(family, ros1, tmp_path, capsys):
    t, v = motion(60)
    path = write_dvl_bag(tmp_path / ("d.bag" if ros1 else "d"), t, v, A50, family, ros1, BAD_BEAMS, BAD_VELOCITY)
    assert importlog.main([str(path), "--out", str(tmp_path / "log"), "--mission", "m", "--topic", "dvl=/dvl"]) == 0
    assert "no IMU" in capsys.readouterr().out
    traj = logfolder.load_mission(tmp_path / "log", logfolder.mission_number(tmp_path / "log", "m"))
    assert traj.imu is None and traj.gt is None
    good = np.setdiff1d(np.arange(len(t)), sorted(BAD_VELOCITY))
    assert np.isnan(traj.dvl.v[sorted(BAD_VELOCITY)]).all()
    assert np.abs(traj.dvl.v[good] - v[good]).max() < 1e-6  # ds_sensor_msgs' float32 beams, the rest exact
    vehicle = logfolder.read_vehicle(tmp_path / "log")
    if family not in WITH_BEAMS:
        assert traj.dvl.beams is None and vehicle.beam_unit_vectors is None
        return
    for ping, beam in BAD_BEAMS.items():
        assert np.isnan(traj.dvl.beams[ping, beam]) and np.isfinite(np.delete(traj.dvl.beams[ping], beam)).all()
    assert np.isfinite(traj.dvl.beams).sum() == traj.dvl.beams.size - len(BAD_BEAMS)
    T = np.asarray(vehicle.beam_unit_vectors)
    assert vehicle.beam_geometry == ("message" if family in WITH_UNITS else "fitted")
    assert angle_deg(T, A50).max() < 1e-3
    ls = least_squares(traj.dvl.beams, T).velocity
    assert np.abs(ls[good] - v[good]).max() < 1e-5


def test_an_a50_like_dvl_gets_its_geometry_and_noise_from_its_own_log(tmp_path, capsys):
    """The A50's geometry, beam order and 3 mm/s beam noise, its velocity the LS of its noisy beams
    (as a DVL reports it), no unit vectors in its messages: the fitted beams within 0.3 deg, and
    check-data's MAD noise within 15% of 3 mm/s; its JSON reports joined (their covariance kept in
    dvl.parquet and compared with the noise's), their time of validity as the stamps on request; a
    given geometry off the fit, and a wrong frame, warned of."""
    noise = 0.003
    t, v = motion(400, seed=1)
    rng = np.random.default_rng(2)
    n = rng.normal(0, noise, (len(t), 4))
    v_reported = least_squares(v @ A50.T + n, A50).velocity
    path = write_dvl_bag(tmp_path / "a50.bag", t, v_reported, A50, "waterlinked_ros1", True, {}, set(), json_topic=True,
                         beam_noise=(v @ A50.T + n) - v_reported @ A50.T)
    code, _ = imported(tmp_path, "a50", str(path), "--topic", "dvl=/dvl", "--topic", "dvl_json=/dvl/json_data")
    assert code == 0
    vehicle = logfolder.read_vehicle(tmp_path / "log")
    assert vehicle.beam_geometry == "fitted" and angle_deg(np.asarray(vehicle.beam_unit_vectors), A50).max() < 0.3
    traj = logfolder.load_mission(tmp_path / "log", 1)
    assert traj.dvl.covariance is not None and np.allclose(traj.dvl.covariance[0], np.diag([1e-6, 1e-6, 4e-6]))
    assert np.allclose(traj.dvl.t_validity, traj.dvl.t - 0.2, atol=1e-6) and np.allclose(traj.dvl.fom, 0.002)
    # the DVL's own time of validity as the ping's time: 0.2 s before each header stamp
    code, _ = imported(tmp_path, "a50_tov", str(path), "--topic", "dvl=/dvl", "--topic", "dvl_json=/dvl/json_data",
                       "--dvl-stamp", "validity")
    assert code == 0
    info = logfolder.mission_info(tmp_path / "log", logfolder.mission_number(tmp_path / "log", "a50_tov"))
    first = json.loads((tmp_path / "log" / "missions" / "a50" / "mission.json").read_text())
    assert info["start_ns"] == first["start_ns"] - 200_000_000
    # a given geometry 2 deg off the fit, and a frame that turns the fitted beams up, are warned of
    tilted = np.stack([unit(np.deg2rad(24.5), np.deg2rad(a)) for a in (135.0, -135.0, -45.0, 45.0)])
    given = ";".join(",".join(f"{x:.12f}" for x in row) for row in tilted)
    capsys.readouterr()
    assert imported(tmp_path / "other", "a50", str(path), "--topic", "dvl=/dvl", f"--beam-unit-vectors={given}")[0] == 0
    assert "given beam unit vectors are 2.00, 2.00, 2.00, 2.00 deg from the ones fitted" in capsys.readouterr().err
    assert imported(tmp_path / "frd", "a50", str(path), "--topic", "dvl=/dvl", "--frame", "dvl=frd")[0] == 0
    assert "the fitted beams [1, 2, 3, 4] point up" in capsys.readouterr().err
    r = run_app("check-data", "data=log", f"data.root={tmp_path / 'log'}", "data.train=[a50_tov]", "data.test=[a50]",
                "cache_dir=null", "--json", str(tmp_path / "c.json"))
    assert r.returncode == 0, r.stderr
    assert "the DVL by itself" in r.stdout
    dvl = json.loads((tmp_path / "c.json").read_text())["trajectories"]["a50"]["dvl"]
    assert dvl["pings"] == 400 and dvl["invalid_velocity"] == 0 and dvl["invalid_beams"] == [0, 0, 0, 0]
    assert np.abs(np.array(dvl["geometry"]["tilt_deg"]) - 22.5).max() < 0.3
    assert np.abs(np.array(dvl["geometry"]["azimuth_deg"]) - [135, -135, -45, 45]).max() < 0.3
    assert abs(dvl["beam_noise_mps"] - noise) < 0.15 * noise
    assert np.max(dvl["ls_vs_reported_mps"]["rms"]) < 1e-3  # its velocity is its beams' LS, at the fitted geometry
    assert len(dvl["covariance"]["ratio"]) == 3


def test_a_vendor_type_is_mapped_with_field_and_every_problem_comes_at_once(tmp_path, capsys):
    """A type no family matches: the error lists its fields; --field maps them. Two wrong topics and a
    bad --frame are reported in one exit 2."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    from tests.bags import START_NS, stamp
    from tests.dvl_families import make

    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg("float64 velocity\nbool ok\n", "acme_msgs/msg/Transducer"))
    ts.register(get_types_from_msg("std_msgs/Header header\ngeometry_msgs/Vector3 vel\nTransducer[] transducers\n",
                                   "acme_msgs/msg/Doppler"))
    t, v = motion(40)
    with Writer(tmp_path / "acme", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/doppler", "acme_msgs/msg/Doppler", typestore=ts)
        for k, tk in enumerate(t):
            beams = v[k] @ A50.T
            msg = make(ts, "acme_msgs/msg/Doppler", header=stamp(ts, tk),
                       vel=make(ts, "geometry_msgs/msg/Vector3", x=v[k, 0], y=-v[k, 1], z=-v[k, 2]),
                       transducers=[make(ts, "acme_msgs/msg/Transducer", velocity=float(b), ok=True) for b in beams])
            w.write(c, START_NS + int(tk * 1e9), ts.serialize_cdr(msg, "acme_msgs/msg/Doppler"))
    bag = str(tmp_path / "acme")
    assert imported(tmp_path, "x", bag, "--topic", "dvl=/doppler")[0] == 2
    err = capsys.readouterr().err
    assert "matches no DVL family" in err and "transducers[].velocity" in err and "vel" in err
    fields = ["--field", "dvl.velocity=vel", "--field", "dvl.beams=transducers[].velocity", "--field",
              "dvl.beam_valid=transducers[].ok"]
    assert imported(tmp_path, "x", bag, "--topic", "dvl=/doppler", *fields)[0] == 0
    traj = logfolder.load_mission(tmp_path / "log", 1)
    T = np.asarray(logfolder.read_vehicle(tmp_path / "log").beam_unit_vectors)
    assert np.abs(least_squares(traj.dvl.beams, T).velocity - v).max() < 1e-6
    # every problem at once: two topics not in the bag, a frame of no kind, a field that does not resolve
    assert imported(tmp_path, "y", bag, "--topic", "dvl=/doppler", "--topic", "imu=/nope", "--topic", "gt=/gone",
                    "--frame", "sonar=frd", "--field", "dvl.fom=quality")[0] == 2
    err = capsys.readouterr().err
    for expected in ("--topic imu=/nope", "--topic gt=/gone", "--frame sonar=frd", "--field dvl.fom=quality"):
        assert expected in err, err
