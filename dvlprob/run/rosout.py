"""A navigation solution as a ROS 2 MCAP bag (``replay --bag``), to open in Foxglove or PlotJuggler
over the vehicle's own bag: ``/dvlprob/odometry`` (``nav_msgs/Odometry``: position in the vehicle's
local ENU world frame, REP-105, at the mission's ENU origin where its log has one, else at the
first epoch; orientation of its body frame, FLU, in it, REP-103; NED velocity turned into ENU, in
the world frame as a robot_localization odometry gives it; covariance from the filter's P where it
has the states, else -1 on its diagonal) and ``/dvlprob/fix`` (``sensor_msgs/NavSatFix`` of the
body frame: the track). The frames are the vehicle's own (``Trajectory.recording``: its GT
odometry's world and child frames, else the IMU's; REP-105's ``odom`` and ``base_link`` where its
log names none), so that one frame tree holds the two bags; the stamps are the log's own clock,
its ``start_ns`` plus the epoch's time, so that they share one time axis."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dvlprob.data.trajectory import Recording
from dvlprob.earth import ned_displacement
from dvlprob.nav.results import Epoch

#: NED to ENU and FRD to FLU (REP-103).
NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])
NS_PER_S = 1_000_000_000
TOPICS = {"/dvlprob/odometry": "nav_msgs/msg/Odometry", "/dvlprob/fix": "sensor_msgs/msg/NavSatFix"}


def quaternion(C: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, the w-largest branch and the others)."""
    m = C
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        return np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s])
    i = int(np.argmax(np.diag(m)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
    q = np.empty(4)
    q[i], q[j], q[k], q[3] = 0.25 * s, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s, (m[k, j] - m[j, k]) / s
    return q


class SolutionBag:
    """An MCAP bag folder at ``path`` written one epoch at a time (``write``), as the navigator
    solves them: a context manager that closes the bag. Its clock, ENU origin and frames are the
    mission's ``recording`` (module docstring)."""

    def __init__(self, path: Path, recording: Recording):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self.ts = get_typestore(Stores.ROS2_HUMBLE)
        self.recording = recording
        o = recording.origin
        self.origin = None if o is None else np.array([np.deg2rad(o[0]), np.deg2rad(o[1]), o[2]])
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)

    def __enter__(self) -> "SolutionBag":
        self.writer.open()
        self.conn = {topic: self.writer.add_connection(topic, msgtype, typestore=self.ts)
                     for topic, msgtype in TOPICS.items()}
        return self

    def __exit__(self, *exc: object) -> None:
        self.writer.close()

    def write(self, e: Epoch) -> None:
        """One epoch as an ``Odometry`` and a ``NavSatFix`` at its stamp."""
        T, ts, rec = self.ts.types, self.ts, self.recording
        if self.origin is None:
            self.origin = e.pos.copy()
        origin = self.origin
        ns = rec.start_ns + int(round(e.t * NS_PER_S))
        header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // NS_PER_S, nanosec=ns % NS_PER_S),
                                          frame_id=rec.world_frame)
        ned = ned_displacement(origin[0], origin[1], origin[2], e.pos[0], e.pos[1], e.pos[2])
        p, v = NED_TO_ENU @ ned, NED_TO_ENU @ e.v_ned
        q = quaternion(NED_TO_ENU @ e.C @ FRD_TO_FLU)
        pose_cov, twist_cov = np.full(36, 0.0), np.full(36, 0.0)
        pose_cov[[0, 7, 14]] = -1.0  # position not a state: unknown
        n = len(e.P)
        if n > 12:  # position states follow the core 12 (``StateLayout``)
            P_ned = e.P[12:15, 12:15]
            pose_cov.reshape(6, 6)[:3, :3] = NED_TO_ENU @ P_ned @ NED_TO_ENU.T
        pose_cov.reshape(6, 6)[3:, 3:] = NED_TO_ENU @ e.P[3:6, 3:6] @ NED_TO_ENU.T
        twist_cov.reshape(6, 6)[:3, :3] = NED_TO_ENU @ e.P[0:3, 0:3] @ NED_TO_ENU.T
        V3 = T["geometry_msgs/msg/Vector3"]
        odom = T["nav_msgs/msg/Odometry"](
            header=header, child_frame_id=rec.body_frame,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                                                 orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])),
                covariance=pose_cov),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=V3(x=v[0], y=v[1], z=v[2]), angular=V3(x=0.0, y=0.0, z=0.0)),
                covariance=twist_cov))
        self.writer.write(self.conn["/dvlprob/odometry"], ns, ts.serialize_cdr(odom, TOPICS["/dvlprob/odometry"]))
        fix = T["sensor_msgs/msg/NavSatFix"](
            header=T["std_msgs/msg/Header"](stamp=header.stamp, frame_id=rec.body_frame),
            status=T["sensor_msgs/msg/NavSatStatus"](status=0, service=0),
            latitude=float(np.rad2deg(e.pos[0])), longitude=float(np.rad2deg(e.pos[1])), altitude=float(e.pos[2]),
            position_covariance=np.zeros(9), position_covariance_type=0)
        self.writer.write(self.conn["/dvlprob/fix"], ns, ts.serialize_cdr(fix, TOPICS["/dvlprob/fix"]))
