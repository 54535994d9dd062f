import csv
import shutil

import numpy as np
import pytest

from dvlprob.data.akit import load_trajectory, trajectory_files
from dvlprob.core import DataError


def test_loads_real_trajectory(akit_root):
    traj = load_trajectory(akit_root, 12)
    assert traj.imu.acc.shape == (40000, 3) and traj.gt.v_ned.shape == (400, 3) and traj.dvl.v.shape == (400, 3)
    with open(trajectory_files(akit_root, 12)["GT"]) as f:
        rows = list(csv.reader(f))
    assert float(rows[1][2]) == traj.gt.lat[0] and float(rows[-1][9]) == traj.gt.euler[-1, 2]
    np.testing.assert_allclose(np.median(np.diff(traj.imu.t)), 0.01, rtol=1e-3)
    # at near-rest attitude the accelerometer reads about -g on z (body z down)
    assert -10.0 < traj.imu.acc[:, 2].mean() < -9.6
    # GT velocity rotated into the body frame agrees with the recorded DVL to a few cm/s
    assert np.sqrt(np.mean((traj.gt.v_body - traj.dvl.v) ** 2)) < 0.1


@pytest.fixture
def broken(tmp_path, akit_root):
    """A private copy of trajectory 12 to damage."""
    shutil.copytree(akit_root / "Trajectory12", tmp_path / "Trajectory12")
    files = trajectory_files(tmp_path, 12)

    def edit(kind, fn):
        lines = files[kind].read_text().splitlines()
        files[kind].write_text("\n".join(fn(lines)) + "\n")
        return files[kind]

    return tmp_path, edit


def damage_cell(lines, line_no, col, value):
    cells = lines[line_no - 1].split(",")
    cells[col] = value
    lines[line_no - 1] = ",".join(cells)
    return lines


def test_missing_column(broken):
    root, edit = broken
    path = edit("DVL", lambda ls: [ls[0].replace("DVL Y [m/s]", "DVL_Y")] + ls[1:])
    with pytest.raises(DataError, match=rf"{path}.*missing column.*'DVL Y \[m/s\]'"):
        load_trajectory(root, 12)


def test_nan_value(broken):
    root, edit = broken
    path = edit("GT", lambda ls: damage_cell(ls, 101, 5, "nan"))
    with pytest.raises(DataError, match=rf"{path}: line 101: NaN in column 'V East \[m/s\]'"):
        load_trajectory(root, 12)


def test_time_going_backwards(broken):
    root, edit = broken
    path = edit("IMU", lambda ls: damage_cell(ls, 2001, 0, "5.0"))
    with pytest.raises(DataError, match=rf"{path}: line 2001: time 5.0 s does not increase"):
        load_trajectory(root, 12)


def test_truncated_row(broken):
    root, edit = broken
    path = edit("IMU", lambda ls: ls[:-1] + [",".join(ls[-1].split(",")[:3])])
    with pytest.raises(DataError, match=rf"{path}: line 40001: missing value \(truncated row\?\) in column 'ACC Z"):
        load_trajectory(root, 12)


def test_non_numeric_value(broken):
    root, edit = broken
    path = edit("DVL", lambda ls: damage_cell(ls, 7, 1, "2.0x"))
    with pytest.raises(DataError, match=rf"{path}: line 7: non-numeric value '2.0x' in column 'DVL X"):
        load_trajectory(root, 12)


def test_imu_gap(broken):
    root, edit = broken
    path = edit("IMU", lambda ls: ls[:5001] + ls[5101:])
    with pytest.raises(DataError, match=rf"{path}: line 5002: gap of 1.01 s"):
        load_trajectory(root, 12)


def test_wrong_sampling_rate(broken):
    root, edit = broken
    path = edit("IMU", lambda ls: ls[:1] + ls[1::2])
    with pytest.raises(DataError, match=rf"{path}: median sampling interval 0.02 s, expected 0.01 s"):
        load_trajectory(root, 12)


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match="IMU_trajectory3.csv: file not found"):
        load_trajectory(tmp_path, 3)


def test_a_trajectory_is_read_once_per_process_while_its_files_are_the_same(broken, monkeypatch):
    """``dvlprob.data.load_trajectory`` reads the files once and hands out copies (a change to one
    does not reach the next); a file edited in place, even to the same size, is read again; a
    missing file is still the reader's error, naming it."""
    from dvlprob import data, memo

    monkeypatch.setattr(data, "trajectories", memo.Remembered(data.REMEMBERED_BYTES))
    reads = []
    read = data.read_trajectory
    monkeypatch.setattr(data, "read_trajectory", lambda *a: reads.append(a) or read(*a))
    root, edit = broken
    first = data.load_trajectory(root, 12)
    first.dvl.v[:] = 0.0
    again = data.load_trajectory(root, 12)
    assert len(reads) == 1 and np.abs(again.dvl.v).max() > 1.0
    dvl = trajectory_files(root, 12)["DVL"]
    text = dvl.read_bytes()
    row = text.index(b"\n", text.index(b"\n") + 1) + 1  # the second sample's row
    at = text.index(b",", row) + 1  # the first digit of its x velocity: one byte, the same size
    dvl.write_bytes(text[:at] + bytes([ord("0") + (text[at] - ord("0") + 1) % 10]) + text[at + 1:])
    edited = data.load_trajectory(root, 12)
    assert len(reads) == 2 and not np.array_equal(edited.dvl.v, again.dvl.v)
    trajectory_files(root, 12)["GT"].unlink()
    with pytest.raises(DataError, match="GT_trajectory12.csv: file not found"):
        data.load_trajectory(root, 12)
