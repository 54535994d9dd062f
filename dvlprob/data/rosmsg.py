"""ROS messages as the log's arrays: each stream's accepted types (the DVL's are matched by their
fields, ``dvlprob.data.dvlmsg``), the conventions of its frames
(REP-103 body FLU, REP-105 world ENU, or FRD/NED) turned exactly into the project's FRD/NED, and
the decoding of one deserialised message, or of a run of ``sensor_msgs/Imu`` messages of one
length as one array (``decode_imu_block``, checked against rosbags by ``block_agrees``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dvlprob.core import DataError
from dvlprob.rotations import dcm_to_euler

#: Nanoseconds per second (header stamps are int64 ns).
NS = 1_000_000_000
#: sensor_msgs/Imu after its header: orientation (4), its covariance (9), angular velocity (3),
#: covariance (9), linear acceleration (3), covariance (9), all float64.
IMU_DOUBLES = 37
#: The accepted message types of each stream but the DVL's (``dvlprob.data.dvlmsg``: by its fields).
TYPES = {
    "imu": ("sensor_msgs/msg/Imu",),
    "gt": ("nav_msgs/msg/Odometry",),
    "depth": ("sensor_msgs/msg/FluidPressure",),
    "fix": ("geometry_msgs/msg/PoseWithCovarianceStamped", "sensor_msgs/msg/NavSatFix"),
}
#: FLU <-> FRD (body) and ENU <-> NED (world): each its own inverse.
FLU_FRD = np.diag([1.0, -1.0, -1.0])
ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def normalise_type(msgtype: str) -> str:
    """ROS 1 spells ``pkg/Name``, ROS 2 ``pkg/msg/Name``; rosbags gives ROS 2 spelling for both."""
    parts = msgtype.split("/")
    return "/".join([parts[0], "msg", parts[-1]]) if len(parts) == 2 else msgtype


def quaternion_dcm(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (K, 3, 3) of unit quaternions q (K, 4) as ROS orders them (x, y, z, w)."""
    x, y, z, w = (q[:, i] for i in range(4))
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


@dataclass(frozen=True)
class Frames:
    """A stream's conventions: the body frame (``flu`` or ``frd``) and the world frame (``enu`` or ``ned``)."""

    body: str = "flu"
    world: str = "enu"

    def vector(self, v: np.ndarray) -> np.ndarray:
        """Body-frame vectors (K, 3) into FRD."""
        return v @ FLU_FRD if self.body == "flu" else v

    def attitude(self, q: np.ndarray) -> np.ndarray:
        """Roll, pitch, yaw (K, 3) [rad] of FRD in NED from the quaternions (K, 4) of the body in the world."""
        C = quaternion_dcm(q / np.linalg.norm(q, axis=1, keepdims=True))
        if self.world == "enu":
            C = ENU_NED @ C
        if self.body == "flu":
            C = C @ FLU_FRD
        return dcm_to_euler(C)

    def position(self, p: np.ndarray, origin: tuple[float, float, float] | None, topic: str) -> np.ndarray:
        """Local positions (K, 3) [m] in the world frame about ``origin`` (lat, lon [deg], alt [m]) into
        geodetic latitude, longitude [rad] and altitude [m] (pymap3d, WGS-84)."""
        import pymap3d

        if origin is None:
            raise DataError(f"{topic}: local positions need the frame's geodetic origin: --origin LAT_DEG,LON_DEG,ALT_M")
        enu = p if self.world == "enu" else p @ ENU_NED
        lat, lon, alt = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], *origin)
        return np.column_stack([np.deg2rad(lat), np.deg2rad(lon), alt])


def decode_imu_block(raw: list[bytes], cdr: bool) -> tuple[np.ndarray, np.ndarray] | None:
    """Stamps (K,) [ns] and the 37 float64 (K, 37) of Imu messages of one length, or None when
    the layout is not the fixed one (a big-endian CDR message, say)."""
    first = raw[0]
    if cdr:
        if first[1] != 1:  # CDR_LE
            return None
        length = int.from_bytes(first[12:16], "little")  # frame_id's length with its NUL, after the header
        start = 4 + ((12 + length + 7) // 8) * 8  # float64 aligned to 8 from the data's start
    else:
        length = int.from_bytes(first[12:16], "little")
        start = 16 + length
    if start + 8 * IMU_DOUBLES != len(first):
        return None
    block = np.frombuffer(b"".join(raw), dtype=np.uint8).reshape(len(raw), len(first))
    sec = block[:, 4:8].copy().view("<i4" if cdr else "<u4")[:, 0].astype(np.int64)
    nsec = block[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
    doubles = block[:, start:].copy().view("<f8")
    return sec * NS + nsec, doubles


def imu_values(doubles: np.ndarray) -> dict[str, np.ndarray]:
    """An Imu's orientation (x, y, z, w), its covariance's first entry, angular velocity and linear
    acceleration from its 37 float64 (K, 37)."""
    return {"q": doubles[:, 0:4], "q_cov0": doubles[:, 4], "gyro": doubles[:, 13:16], "acc": doubles[:, 25:28]}


def decode_message(kind: str, msgtype: str, msg: Any) -> dict[str, Any]:
    """One message's values for ``kind``."""
    if kind == "imu":
        return {"q": [msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w],
                "q_cov0": msg.orientation_covariance[0], "gyro": xyz(msg.angular_velocity),
                "acc": xyz(msg.linear_acceleration)}
    if kind == "gt":
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        return {"p": xyz(p), "q": [o.x, o.y, o.z, o.w], "v": xyz(msg.twist.twist.linear)}
    if kind == "depth":
        return {"pressure": msg.fluid_pressure}
    if msgtype.endswith("NavSatFix"):
        cov = np.asarray(msg.position_covariance, dtype=float)
        return {"geodetic": [msg.latitude, msg.longitude, msg.altitude],
                "std": float(np.sqrt(0.5 * (cov[0] + cov[4]))) if msg.position_covariance_type else np.nan}
    cov = np.asarray(msg.pose.covariance, dtype=float)
    return {"p": xyz(msg.pose.pose.position), "std": float(np.sqrt(0.5 * (cov[0] + cov[7]))) if cov.any() else np.nan}


def xyz(v: Any) -> list[float]:
    return [v.x, v.y, v.z]


def block_agrees(block: tuple[np.ndarray, np.ndarray], msg: Any) -> bool:
    """Whether the array decoding of a block's first message is rosbags' to the bit."""
    expected = decode_message("imu", "", msg)
    got = imu_values(block[1][:1])
    return block[0][0] == stamp_ns(msg) and all(np.array_equal(np.asarray(expected[k], dtype=float).ravel(),
                                                               got[k].ravel()) for k in expected)


def stamp_ns(msg: Any) -> int:
    """A message's header stamp [ns since the epoch] (ROS 1's ``secs/nsecs`` as rosbags names ROS 2's)."""
    return int(msg.header.stamp.sec) * NS + int(msg.header.stamp.nanosec)


def stacked(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    return {k: np.asarray([r[k] for r in rows], dtype=float) for k in rows[0]}
