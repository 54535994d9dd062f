"""ROS bags written with ``rosbags`` itself from a ``Trajectory`` (A-KIT's or the simulator's), as a
vehicle's driver would record them: body FLU, world ENU, absolute header stamps, the DVL's own
beams at a geometry of its own. The conversions here use scipy's rotations and pymap3d, apart
from the importer's own code, so that a test of the importer compares two implementations."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pymap3d
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from scipy.spatial.transform import Rotation

from dvlprob.data.trajectory import Trajectory
from dvlprob.rotations import euler_to_dcm

#: 2026-06-01 00:00:00 UTC [ns]: an absolute start, where a float64 of seconds since 1970 resolves only 0.2 us.
START_NS = 1_780_272_000_000_000_000
ORIGIN = (32.86, 34.92, 0.0)
FLU = np.diag([1.0, -1.0, -1.0])
ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: marine_acoustic_msgs/Dvl and Water Linked's dvl_msgs/DVL, as their packages define them (no
#: typestore of rosbags has them: the reader must take them from the bag).
MARINE_DVL = """
std_msgs/Header header
uint8 velocity_mode
uint8 dvl_type
geometry_msgs/Vector3 velocity
float64[9] velocity_covar
float64 altitude
float64 course_gnd
float64 speed_gnd
float64 sound_speed
uint8 beam_ranges_valid
uint8 beam_velocities_valid
geometry_msgs/Vector3[4] beam_unit_vec
float64[4] range
float64[4] range_covar
float64[4] beam_quality
float64[4] beam_velocity
float64[4] beam_velocity_covar
uint8 num_good_beams
"""
WL_BEAM = """
int64 id
float64 velocity
float64 distance
float64 rssi
float64 nsd
bool valid
"""
WL_DVL = """
std_msgs/Header header
float64 time
geometry_msgs/Vector3 velocity
float64 fom
float64[9] covariance
float64 altitude
dvl_msgs/DVLBeam[] beams
bool velocity_valid
int64 status
string form
"""


def other_geometry(tilt_deg: float = 25.0, order=(2, 0, 3, 1)) -> np.ndarray:
    """A DVL's beam unit vectors (4, 3) in FRD that are not dvlprob's default: another tilt,
    beams at 0/90/180/270 deg and in another order."""
    yaw = np.deg2rad(90.0 * np.arange(4))
    th = np.deg2rad(tilt_deg)
    T = np.column_stack([np.cos(yaw) * np.sin(th), np.sin(yaw) * np.sin(th), np.full(4, np.cos(th))])
    return T[list(order)]


@dataclass
class BagSpec:
    """What a test bag holds beyond the trajectory: the storage (``ros1``, ``sqlite3``, ``mcap``),
    the DVL's message type (``marine``, ``waterlinked``, ``twist``) and beam geometry T (FRD),
    pings whose beam ``invalid_beam`` is flagged invalid, repeated and swapped IMU messages, and
    which streams are written (``gt``, ``depth``, ``fix`` from GT; ``orientation``: the IMU's
    attitude from GT)."""

    storage: str = "mcap"
    dvl_type: str = "marine"
    T: np.ndarray = field(default_factory=other_geometry)
    invalid_pings: tuple[int, ...] = ()
    invalid_beam: int = 1
    repeats: tuple[int, ...] = ()
    swaps: tuple[int, ...] = ()
    streams: tuple[str, ...] = ("gt",)
    orientation: bool = False
    fix_every: int = 10
    imu_stop_s: float | None = None
    #: (first IMU message, seconds): the IMU's header stamps from that message on moved by the
    #: seconds, its arrival order kept (a driver's clock reset).
    stamp_shift: tuple[int, float] | None = None
    #: Whether the IMU is written; the span [s] of the DVL, GT, depth and fixes written (a piece of
    #: a split recording); every stamp's time scaled by ``time_scale`` (a clock that runs fast: the
    #: rates measured from the stamps jitter from mission to mission).
    imu: bool = True
    window: tuple[float, float] | None = None
    time_scale: float = 1.0


#: The frames a vehicle's messages name (REP-105): GT's odometry is of ``base_link`` in ``odom``.
WORLD_FRAME, BODY_FRAME = "odom", "base_link"


def stamp(ts, t: float, seq: int = 0, scale: float = 1.0, frame_id: str = BODY_FRAME):
    ns = START_NS + int(round(t * scale * 1e9))
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    time = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    return Header(seq=seq, stamp=time, frame_id=frame_id) if "seq" in Header.__dataclass_fields__ \
        else Header(stamp=time, frame_id=frame_id)


def quat(C_enu_flu: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(C_enu_flu).as_quat()  # x, y, z, w


def write_bag(path: Path, traj: Trajectory, spec: BagSpec) -> Path:
    """Write ``traj`` as a bag at ``path`` (a file for ROS 1, a folder for ROS 2); returns it."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

    ros1 = spec.storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(MARINE_DVL, "marine_acoustic_msgs/msg/Dvl"))
    ts.register(get_types_from_msg(WL_BEAM, "dvl_msgs/msg/DVLBeam"))
    ts.register(get_types_from_msg(WL_DVL, "dvl_msgs/msg/DVL"))
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    T = ts.types
    V3 = lambda v: T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))  # noqa: E731
    P3 = lambda v: T["geometry_msgs/msg/Point"](x=float(v[0]), y=float(v[1]), z=float(v[2]))  # noqa: E731
    Q = lambda q: T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])  # noqa: E731
    zeros9 = np.zeros(9)
    messages: list[tuple[str, int, bytes]] = []  # topic, record time [ns], data

    imu = traj.imu
    keep = imu.t <= spec.imu_stop_s if spec.imu_stop_s is not None else np.ones(len(imu.t), bool)
    keep &= spec.imu
    inside_window = lambda t: spec.window is None or spec.window[0] <= t < spec.window[1]  # noqa: E731
    at = lambda t: START_NS + int(t * spec.time_scale * 1e9)  # noqa: E731  the record time of stamp t
    inside = np.clip(imu.t, traj.gt.t[0], traj.gt.t[-1]) if traj.gt is not None else imu.t
    C_imu = euler_to_dcm(traj.gt.at(inside).euler) if spec.orientation else None
    order = list(np.flatnonzero(keep))
    recorded = [at(imu.t[k]) for k in order]  # arrival order: a swap is recorded out of order
    for i in spec.swaps:
        order[i], order[i + 1] = order[i + 1], order[i]
    for j, k in enumerate(order):
        q = quat(ENU @ C_imu[k] @ FLU) if C_imu is not None else np.zeros(4)
        cov = zeros9.copy() if C_imu is not None else np.r_[-1.0, np.zeros(8)]
        shift = spec.stamp_shift[1] if spec.stamp_shift is not None and j >= spec.stamp_shift[0] else 0.0
        msg = T["sensor_msgs/msg/Imu"](header=stamp(ts, imu.t[k] + shift, j, spec.time_scale), orientation=Q(q), orientation_covariance=cov,
                                       angular_velocity=V3(FLU @ imu.gyro[k]), angular_velocity_covariance=zeros9,
                                       linear_acceleration=V3(FLU @ imu.acc[k]), linear_acceleration_covariance=zeros9)
        data = ser(msg, "sensor_msgs/msg/Imu")
        messages.append(("/imu", recorded[j], data))
        if j in spec.repeats:
            messages.append(("/imu", recorded[j] + 1, data))

    units_flu = spec.T @ FLU
    beams = traj.dvl.v @ spec.T.T  # exact beams of the recorded velocity at the DVL's geometry
    msgtype = {"marine": "marine_acoustic_msgs/msg/Dvl", "waterlinked": "dvl_msgs/msg/DVL"}.get(
        spec.dvl_type, "geometry_msgs/msg/TwistWithCovarianceStamped")
    for k, t in enumerate(traj.dvl.t):
        if not inside_window(t):
            continue
        v_flu = FLU @ traj.dvl.v[k]
        valid = np.ones(4, bool)
        if k in spec.invalid_pings:
            valid[spec.invalid_beam] = False
        if spec.dvl_type == "marine":
            msg = T["marine_acoustic_msgs/msg/Dvl"](
                header=stamp(ts, t, 0, spec.time_scale), velocity_mode=0, dvl_type=0, velocity=V3(v_flu), velocity_covar=zeros9 + 1e-4,
                altitude=20.0, course_gnd=0.0, speed_gnd=0.0, sound_speed=1500.0, beam_ranges_valid=1,
                beam_velocities_valid=1, beam_unit_vec=[V3(u) for u in units_flu], range=np.full(4, 20.0),
                range_covar=np.zeros(4), beam_quality=np.ones(4), beam_velocity=beams[k],
                beam_velocity_covar=np.where(valid, 1e-4, -1.0), num_good_beams=int(valid.sum()))
            msgtype = "marine_acoustic_msgs/msg/Dvl"
        elif spec.dvl_type == "waterlinked":
            Beam = T["dvl_msgs/msg/DVLBeam"]
            msg = T["dvl_msgs/msg/DVL"](
                header=stamp(ts, t, 0, spec.time_scale), time=0.0, velocity=V3(v_flu), fom=0.01, covariance=zeros9, altitude=20.0,
                beams=[Beam(id=i, velocity=float(beams[k, i]), distance=20.0, rssi=-30.0, nsd=-90.0, valid=bool(valid[i]))
                       for i in range(4)], velocity_valid=True, status=0, form="json_v3")
            msgtype = "dvl_msgs/msg/DVL"
        else:
            tw = T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](
                linear=V3(v_flu), angular=V3(np.zeros(3))), covariance=np.zeros(36))
            msg = T["geometry_msgs/msg/TwistWithCovarianceStamped"](header=stamp(ts, t, 0, spec.time_scale), twist=tw)
            msgtype = "geometry_msgs/msg/TwistWithCovarianceStamped"
        messages.append(("/dvl", at(t), ser(msg, msgtype)))

    if traj.gt is not None:
        g = traj.gt
        e, n, u = pymap3d.geodetic2enu(np.rad2deg(g.lat), np.rad2deg(g.lon), g.alt, *ORIGIN)
        C = euler_to_dcm(g.euler)
        v_flu = np.einsum("ia,kba,kb->ki", FLU, C, g.v_ned)  # FLU C_n^b v^n
        for k, t in enumerate(g.t):
            if not inside_window(t):
                continue
            if "gt" in spec.streams:
                pose = T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
                    position=P3([e[k], n[k], u[k]]), orientation=Q(quat(ENU @ C[k] @ FLU))), covariance=np.zeros(36))
                twist = T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](
                    linear=V3(v_flu[k]), angular=V3(np.zeros(3))), covariance=np.zeros(36))
                msg = T["nav_msgs/msg/Odometry"](header=stamp(ts, t, 0, spec.time_scale, WORLD_FRAME),
                                                 child_frame_id=BODY_FRAME, pose=pose, twist=twist)
                messages.append(("/odom", at(t), ser(msg, "nav_msgs/msg/Odometry")))
            if "depth" in spec.streams:
                p = 101325.0 + 1025.0 * 9.80665 * (-g.alt[k])
                msg = T["sensor_msgs/msg/FluidPressure"](header=stamp(ts, t, 0, spec.time_scale), fluid_pressure=p, variance=0.0)
                messages.append(("/pressure", at(t), ser(msg, "sensor_msgs/msg/FluidPressure")))
            if "fix" in spec.streams and k % spec.fix_every == 0:
                msg = T["sensor_msgs/msg/NavSatFix"](
                    header=stamp(ts, t, 0, spec.time_scale), status=T["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
                    latitude=float(np.rad2deg(g.lat[k])), longitude=float(np.rad2deg(g.lon[k])), altitude=float(g.alt[k]),
                    position_covariance=np.diag([4.0, 4.0, 9.0]).ravel(), position_covariance_type=2)
                messages.append(("/fix", at(t), ser(msg, "sensor_msgs/msg/NavSatFix")))

    types = {"/imu": "sensor_msgs/msg/Imu", "/dvl": msgtype, "/odom": "nav_msgs/msg/Odometry",
             "/pressure": "sensor_msgs/msg/FluidPressure", "/fix": "sensor_msgs/msg/NavSatFix"}
    messages.sort(key=lambda m: m[1])
    if ros1:
        writer = Writer1(path)
    else:
        writer = Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP if spec.storage == "mcap" else StoragePlugin.SQLITE3)
    with writer:
        connections = {topic: writer.add_connection(topic, types[topic], typestore=ts)
                       for topic in dict.fromkeys(m[0] for m in messages)}
        for topic, ns, data in messages:
            writer.write(connections[topic], ns, data)
    return path
