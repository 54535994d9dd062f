"""DVL installation calibration and the data checks, on simulator ground truth and on A-KIT."""

import dataclasses
import json

import numpy as np
import pytest

from dvlprob.calibration import calibrate, motion
from dvlprob.config import SimConfig
from dvlprob.data.akit import write_trajectory
from dvlprob.data.sim import simulate_trajectory
from tests.conftest import run_app

LEVER = np.array([-1.5, 0.0, -0.3])


def turning_missions(numbers, **kw):
    cfg = SimConfig(lever_arm_m=list(LEVER), dvl_noise_std=0.02, **kw)
    return [simulate_trajectory(n, cfg) for n in numbers]


def test_calibrate_recovers_lever_arm_mounting_and_scale():
    cal = calibrate.calibrate(turning_missions(range(1, 5)))
    np.testing.assert_allclose(cal.lever_arm, LEVER, atol=0.1)
    assert (np.abs(cal.theta[:4]) < 3 * cal.se[:4] + 1e-3).all()  # no scale factor, no mounting rotation
    assert cal.rms_after[1] < 0.5 * cal.rms_before[1]  # the lateral velocity is what the lever arm explains
    turned = turning_missions([1, 2], mounting_deg=[0.0, 0.0, 1.0])
    np.testing.assert_allclose(np.rad2deg(calibrate.calibrate(turned).misalignment[2]), 1.0, atol=0.1)  # mounting yaw


def test_correlation_time_of_a_gauss_markov_process():
    """A first-order Gauss-Markov process x_k+1 = a x_k + w has autocorrelation a^k, whose
    trapezoidal integral is (1 + a) / (2 (1 - a)) steps (tau = -dt / ln a for a near 1)."""
    rng, a, dt = np.random.default_rng(0), np.exp(-1.0 / 20.0), 1.0
    series = []
    for _ in range(40):
        x = np.zeros(2000)
        for k in range(1, len(x)):
            x[k] = a * x[k - 1] + rng.standard_normal()
        series.append(x)
    assert abs(motion.correlation_time(series, dt) - (1 + a) / (2 * (1 - a))) < 0.15 * 20.0


def test_log_so3_inverts_the_rotation_vector():
    from dvlprob.rotations import log_so3, rotvec_to_dcm

    phi = np.array([[0.3, -0.2, 1.1], [1e-9, 0.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(log_so3(rotvec_to_dcm(phi)), phi, atol=1e-12)


def check_rows(stdout: str) -> dict[str, str]:
    """The rows of check-data's GT check table by trajectory (the DVL's own table comes before it,
    the installation test's after it)."""
    lines = stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if "dvl-gt raw" in line) + 1
    rows = {}
    for line in lines[start:]:
        if not (line.split() and line.split()[0].isdigit()):
            break
        rows[line.split()[0]] = line
    return rows


def test_check_data_flags_a_corrupted_trajectory(tmp_path):
    """A copy of a clean simulated trajectory with a 0.5 deg/s gyro offset: the IMU checks flag
    it and name the failed check; the clean one passes."""
    clean, bad = turning_missions([1, 2])
    gyro = bad.imu.gyro.copy()
    gyro[:, 2] += np.deg2rad(0.5)
    bad = dataclasses.replace(bad, imu=dataclasses.replace(bad.imu, gyro=gyro))
    for traj in (clean, bad):
        write_trajectory(tmp_path, traj)
    proc = run_app("check-data", "data=akit", f"data.root={tmp_path}", "data.train=[1]", "data.test=[2]",
                   f"dvl.lever_arm_m=[{','.join(map(str, LEVER))}]", "data.installation=configured", "--warn-only")
    assert proc.returncode == 0, proc.stderr
    rows = check_rows(proc.stdout)
    assert rows["1"].rstrip().endswith("ok")
    assert "IMU-GT rate RMS" in rows["2"] and "pure-INS attitude drift" in rows["2"]
    flagged = run_app("check-data", "data=akit", f"data.root={tmp_path}", "data.train=[1]", "data.test=[2]",
                      f"dvl.lever_arm_m=[{','.join(map(str, LEVER))}]", "data.installation=configured")
    assert flagged.returncode == 4 and "flags trajectories [2]" in flagged.stderr  # not a silent pass
    missing = run_app("check-data", "data=akit", f"data.root={tmp_path}", "data.train=[1]", "data.test=[3]")
    assert missing.returncode == 2 and "Trajectory3" in missing.stderr


@pytest.mark.slow
def test_akit_lever_arm_is_behind_the_imu_and_the_test_trajectories_pass(akit_root, tmp_path):
    """The DVL 1.9 m behind GT's point once its clock is fitted with it (1.5 m without: the two are
    confounded in steady turns, PROVENANCE.md); the test trajectories pass the checks."""
    proc = run_app("calibrate", "data=akit", f"data.root={akit_root}", f"cache_dir={tmp_path}",
                   "data.gt_velocity=recorded")  # as the motion constraint's defaults were measured
    assert proc.returncode == 0, proc.stderr
    lever_x = float(next(line.split()[1] for line in proc.stdout.splitlines() if line.strip().startswith("lever_x_m")))
    assert -2.0 < lever_x < -1.8
    # the motion constraint's defaults are what calibrate prints for the Snapir
    assert "ekf.constraint_std_mps=[0.234,0.051] ekf.constraint_time_s=[28.6,3.8]" in proc.stdout
    proc = run_app("check-data", "data=akit", f"data.root={akit_root}", "data.train=[4]", "data.test=[12,13]",
                   "dvl.lever_arm_m=[-1.5,0,-0.3]", f"cache_dir={tmp_path}")
    rows = check_rows(proc.stdout)
    assert rows["12"].rstrip().endswith("ok") and rows["13"].rstrip().endswith("ok")
    assert "pure-INS attitude drift" in rows["4"]  # PROVENANCE.md: the rebuilt IMU of 4 disagrees with GT


def test_calibrate_is_a_tool_it_fits_what_it_is_given_and_always_the_clock(tmp_path):
    """Issue 30: calibrate fits data.train whatever data.test says (here the default test set, which
    overlaps it), fits the DVL's clock offsets whatever data.dvl_time_offsets says (data=sim runs
    with none), finds the simulator's 0.7 s within 0.05 s on every mission, and with the offsets
    held at 0 (--fix-time-offsets) the 0.7 s turns into a vertical lever arm beyond any vehicle's,
    of which it warns."""
    from tests.conftest import run_app

    sim = ["data=sim", "dvl.true_time_offset_s=0.7", f"data.root={tmp_path}/sim", "data.sim.n_trajectories=2",
           "data.train=[1,2]", "cache_dir=null"]
    fits = []
    for extra in ([], ["--fix-time-offsets"]):
        r = run_app("calibrate", *sim, "--json", str(tmp_path / "c.json"), *extra)
        assert r.returncode == 0, r.stderr
        fits.append((json.loads((tmp_path / "c.json").read_text()), r.stderr))
    (fitted, err), (fixed, fixed_err) = fits
    assert all(abs(o["value"] - 0.7) < 0.05 for o in fitted["time_offset_s"].values()) and not fitted["warnings"]
    assert all(o["value"] == 0.0 for o in fixed["time_offset_s"].values())
    assert fixed["installation"]["lever_z_m"]["value"] > 2.0 and "lever arm z" in fixed_err and fixed["warnings"]


def test_a_trajectory_installed_elsewhere_rejects_the_common_installation_and_is_not_moved():
    """Six simulated missions share a lever arm; a seventh has its DVL 1.2 m elsewhere. Against
    the common fit of the six, the seventh's own lever arm is rejected at 99% and none of the six's
    (the dispersion phi from the six themselves), and ``Installation.prepared`` moves GT of the
    six to the IMU's point by the common lever arm but leaves the seventh's GT at its configured
    point."""
    from dvlprob.calibration.installation import Installation, TimeOffset
    from dvlprob.calibration.acceptance import installation_tests

    sim = SimConfig(duration_s=200.0, gt_samples=200, dvl_noise_std=0.01, lever_arm_m=[-1.5, 0.0, 0.3])
    shared = [simulate_trajectory(n, sim) for n in range(1, 7)]
    elsewhere = simulate_trajectory(7, dataclasses.replace(sim, lever_arm_m=[-0.5, 0.8, 0.3]))
    common = calibrate.calibrate(shared, time_offsets=False)
    tests = installation_tests(None, shared + [elsewhere], common, [1, 2, 3, 4, 5, 6], time_offsets=False)
    assert [n for n, r in tests.items() if r["rejects_common"]] == [7], tests
    assert tests[7]["p_value"] < 1e-6 and min(tests[n]["p_value"] for n in range(1, 7)) > 0.01
    mount = Installation(np.array([1.0, 0.0, 0.0]), "test", {n: TimeOffset(0.0, 0.0, "none") for n in range(1, 8)},
                         tests=tests, configured_gt_lever_arm=np.zeros(3))
    assert mount.not_moved == [7]
    few = installation_tests(None, shared[:3] + [elsewhere], common, [1, 2, 3], time_offsets=False)
    assert all(r["rejects_common"] is None for r in few.values())  # too few to know phi: nothing decided
    moved = mount.prepared(shared + [elsewhere])
    np.testing.assert_array_equal(moved[-1].gt.lat, elsewhere.gt.lat)
    assert np.abs(moved[0].gt.lat - shared[0].gt.lat).max() > 0
