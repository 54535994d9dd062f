"""import-log's speed on a long MCAP bag, side by side in one run: rosbags reading the raw messages,
rosbags deserialising them one by one, and ``dvlprob import-log`` end to end in a new process
(start-up, reading, decoding, sorting, the Parquet tables), in messages per second.

The bag is a 100 Hz IMU (``sensor_msgs/Imu``) and a 1 Hz DVL (``marine_acoustic_msgs/Dvl``, its
type only in the bag) of a steady vehicle; its IMU messages are made from one serialised template
with their stamps and values patched in, so that writing it is quick (the writer is not measured).
Goal (issue 29): at least 50,000 messages per second end to end.

    .venv/bin/python benchmarks/import_log.py [--hours 1.5]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.bags import MARINE_DVL, START_NS, other_geometry  # noqa: E402

IMU_HZ, DVL_HZ = 100, 1


def write_long_bag(path: Path, hours: float) -> int:
    """An MCAP bag of ``hours`` of IMU and DVL; returns its message count."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(MARINE_DVL, "marine_acoustic_msgs/msg/Dvl"))
    T = ts.types
    V3 = lambda v: T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))  # noqa: E731
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="imu_link")
    imu = T["sensor_msgs/msg/Imu"](header=header, orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                                   orientation_covariance=np.zeros(9), angular_velocity=V3([0, 0, 0]),
                                   angular_velocity_covariance=np.zeros(9), linear_acceleration=V3([0, 0, 9.81]),
                                   linear_acceleration_covariance=np.zeros(9))
    template = np.frombuffer(ts.serialize_cdr(imu, "sensor_msgs/msg/Imu"), dtype=np.uint8)
    start = len(template) - 8 * 37
    n = int(hours * 3600 * IMU_HZ)
    stamps = START_NS + np.arange(n, dtype=np.int64) * (1_000_000_000 // IMU_HZ)
    rng = np.random.default_rng(0)
    block = np.tile(template, (n, 1))
    block[:, 4:8] = (stamps // 1_000_000_000).astype("<i4").view(np.uint8).reshape(n, 4)
    block[:, 8:12] = (stamps % 1_000_000_000).astype("<u4").view(np.uint8).reshape(n, 4)
    doubles = np.tile(np.frombuffer(template[start:].tobytes(), "<f8"), (n, 1))
    doubles[:, 13:16] = 1e-3 * rng.standard_normal((n, 3))
    doubles[:, 25:28] = [0.0, 0.0, 9.81] + 1e-2 * rng.standard_normal((n, 3))
    block[:, start:] = doubles.view(np.uint8)
    units = other_geometry() @ np.diag([1.0, -1.0, -1.0])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        c_imu = writer.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
        c_dvl = writer.add_connection("/dvl", "marine_acoustic_msgs/msg/Dvl", typestore=ts)
        for k in range(n):
            writer.write(c_imu, int(stamps[k]), block[k].tobytes())
            if k % (IMU_HZ // DVL_HZ) == 0:
                v = [1.5, 0.0, 0.0]
                s = int(stamps[k])
                msg = T["marine_acoustic_msgs/msg/Dvl"](
                    header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
                        sec=s // 1_000_000_000, nanosec=s % 1_000_000_000), frame_id="dvl"),
                    velocity_mode=0, dvl_type=0, velocity=V3(v), velocity_covar=np.full(9, 1e-4), altitude=20.0,
                    course_gnd=0.0, speed_gnd=1.5, sound_speed=1500.0, beam_ranges_valid=1, beam_velocities_valid=1,
                    beam_unit_vec=[V3(u) for u in units], range=np.full(4, 20.0), range_covar=np.zeros(4),
                    beam_quality=np.ones(4), beam_velocity=units @ v, beam_velocity_covar=np.full(4, 1e-4),
                    num_good_beams=4)
                writer.write(c_dvl, s, ts.serialize_cdr(msg, "marine_acoustic_msgs/msg/Dvl"))
    return n + n // (IMU_HZ // DVL_HZ)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hours", type=float, default=1.5, help="the bag's length (11 h is 4 million IMU messages)")
    args = p.parse_args()
    from rosbags.highlevel import AnyReader

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "long"
        t0 = time.perf_counter()
        count = write_long_bag(bag, args.hours)
        print(f"bag: {count:,} messages ({args.hours:g} h at {IMU_HZ} Hz IMU, {DVL_HZ} Hz DVL), "
              f"written in {time.perf_counter() - t0:.1f} s")
        t0 = time.perf_counter()
        with AnyReader([bag]) as reader:
            raw = sum(1 for _ in reader.messages())
        raw_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        with AnyReader([bag]) as reader:
            for c, _, data in reader.messages():
                reader.deserialize(data, c.msgtype)
        deser_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "dvlprob", "import-log", str(bag), "--out", str(Path(tmp) / "log"),
                        "--mission", "long", "--topic", "imu=/imu", "--topic", "dvl=/dvl"], check=True,
                       stdout=subprocess.DEVNULL, cwd=ROOT)
        import_s = time.perf_counter() - t0
    print(f"{'':38} {'s':>7} {'msg/s':>10}")
    for label, s in (("rosbags: raw messages", raw_s), ("rosbags: deserialised one by one", deser_s),
                     ("dvlprob import-log (new process)", import_s)):
        print(f"{label:38} {s:7.1f} {raw / s:10,.0f}")
    print(f"import-log / deserialising one by one: {deser_s / import_s:.2f}x faster; goal 50,000 msg/s: "
          f"{'met' if raw / import_s >= 50_000 else 'missed'}")


if __name__ == "__main__":
    main()
