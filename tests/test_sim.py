import numpy as np
import pytest

from dvlprob.config import IMUErrorConfig, SimConfig
from dvlprob.data.akit import load_trajectory
from dvlprob.data.sim import simulate_missions, simulate_trajectory
from dvlprob.nav.ins import dead_reckon
from dvlprob.rotations import dcm_to_euler, wrap_angle

ERROR_FREE = SimConfig(imu_errors=IMUErrorConfig(enabled=False))


def ins_errors(traj):
    idx, states = dead_reckon(traj.imu, traj.gt)
    v = np.array([s.v for s in states])
    euler = dcm_to_euler(np.array([s.C for s in states]))
    dv = np.abs(v - traj.gt.v_ned[idx]).max()
    de = np.rad2deg(np.abs(wrap_angle(euler - traj.gt.euler[idx]))).max()
    return dv, de


@pytest.mark.parametrize("number", [1, 12])
def test_error_free_imu_reproduces_truth(number):
    """Integrating the simulator's error-free IMU with the INS gives back its own truth."""
    traj = simulate_trajectory(number, ERROR_FREE)
    assert np.ptp(np.unwrap(traj.gt.euler[:, 2])) > np.deg2rad(60)  # the mission does turn
    dv, de = ins_errors(traj)
    assert dv < 1e-3 and de < 1e-3, (dv, de)


def test_imu_errors_make_the_ins_drift():
    dv, de = ins_errors(simulate_trajectory(12, SimConfig()))
    assert dv > 1e-3  # the IMU errors are really there, and the check above can fail


def test_mission_envelope():
    for n in (2, 7):
        traj = simulate_trajectory(n, SimConfig())
        speed = np.linalg.norm(traj.gt.v_ned, axis=1)
        assert 0.95 < speed.min() and speed.max() < 2.6
        assert (traj.gt.alt < 0).all()  # stays submerged
        np.testing.assert_allclose(np.diff(traj.gt.t), 400 / 399)
        np.testing.assert_allclose(traj.gt.v_body, traj.dvl.v, atol=1e-12)


def test_written_missions_read_back(tmp_path):
    cfg = SimConfig(n_trajectories=2, duration_s=30.0, gt_samples=30,
                    imu_errors=IMUErrorConfig(quantization=1e-4))
    root = simulate_missions(tmp_path, cfg)
    assert simulate_missions(tmp_path, cfg) == root  # cached by config key
    direct = simulate_trajectory(2, cfg)
    read = load_trajectory(root, 2, imu_rate_hz=100.0, dvl_rate_hz=1.0)
    np.testing.assert_allclose(read.imu.gyro, direct.imu.gyro, atol=1e-12)
    np.testing.assert_allclose(np.round(read.imu.gyro / 1e-4), read.imu.gyro / 1e-4, atol=1e-6)
    np.testing.assert_allclose(read.gt.lat, direct.gt.lat, rtol=1e-11)
    np.testing.assert_allclose(read.dvl.v, direct.dvl.v, atol=1e-11)


def test_parallel_writers_of_the_same_missions_both_succeed(tmp_path):
    from concurrent.futures import ProcessPoolExecutor

    cfg = SimConfig(n_trajectories=2, duration_s=30.0, gt_samples=30)
    with ProcessPoolExecutor(2) as pool:
        roots = list(pool.map(simulate_missions, [tmp_path, tmp_path], [cfg, cfg]))
    assert roots[0] == roots[1] and load_trajectory(roots[0], 2, 100.0, 1.0).imu.t.size == 3000
    assert [p.name for p in tmp_path.iterdir()] == [roots[0].name]  # no temporary folder left


def test_a_long_mission_is_simulated_and_written_in_chunks_that_join_up(tmp_path, monkeypatch):
    """A 250 s mission in chunks of 100 s (three; ``CHUNK_S`` is 600 s, the test's is shorter to
    be quick): with an error-free IMU it is the mission made in one chunk to rounding (IMU 1e-12
    relative, GT positions 1e-6 m); the INS on it still reproduces its truth across the joins; and
    the file written a chunk at a time reads back as the mission in memory. With IMU errors the
    accelerometer's bias and noise of the first chunk are those of the mission in one chunk (the
    same stream, drawn in the same order)."""
    from dvlprob.data import sim

    cfg = SimConfig(n_trajectories=1, duration_s=250.0, gt_samples=250, imu_errors=IMUErrorConfig(enabled=False))
    noisy = SimConfig(duration_s=250.0, gt_samples=250)
    whole, one = simulate_trajectory(1, cfg), simulate_trajectory(1, noisy)
    monkeypatch.setattr(sim, "CHUNK_S", 100.0)
    chunked, long = simulate_trajectory(1, cfg), simulate_trajectory(1, noisy)
    assert len(chunked.imu.t) == len(whole.imu.t) == 25000
    np.testing.assert_array_equal(chunked.imu.t, whole.imu.t)
    for a, b in ((chunked.imu.acc, whole.imu.acc), (chunked.imu.gyro, whole.imu.gyro)):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    assert np.abs(chunked.gt.lat - whole.gt.lat).max() * 6.4e6 < 1e-6 and np.isfinite(chunked.gt.alt).all()
    dv, de = ins_errors(chunked)
    assert dv < 1e-3 and de < 1e-3, (dv, de)
    np.testing.assert_array_equal(long.imu.acc[:10000], one.imu.acc[:10000])
    assert not np.array_equal(long.imu.acc[10000:], one.imu.acc[10000:])  # later draws differ: the test sees it
    root = simulate_missions(tmp_path, cfg)
    read = load_trajectory(root, 1, imu_rate_hz=100.0, dvl_rate_hz=1.0)
    np.testing.assert_allclose(read.imu.acc, chunked.imu.acc, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(read.gt.lat, chunked.gt.lat, rtol=1e-11)
