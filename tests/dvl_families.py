"""DVL-only ROS bags of every DVL message family dvlprob reads, written with ``rosbags`` from each
family's published ``.msg`` definitions (the drivers' repositories: Water Linked's dvl-a50-ros-driver
for ROS 1 and ROS 2, WHOI DSL's ds_msgs, UUV Simulator's uuv_sensor_ros_plugins_msgs, with COLA2's
and Stonefish's copies of it, nortek_dvl, marine_acoustic_msgs, geometry_msgs) and each family's own
validity conventions for an invalid beam and an invalid velocity. A message is built from its
definition (``make``: every field its zero value unless given), so a test sets only what the
family means."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from tests.bags import FLU, MARINE_DVL, START_NS, WL_BEAM, WL_DVL, stamp

WL_DVL_ROS1 = """
Header header
float64 time
geometry_msgs/Vector3 velocity
float64 fom
float64 altitude
DVLBeam[] beams
bool velocity_valid
int64 status
string form
"""
UUV_BEAM = """
float64 range
float64 range_covariance
float64 velocity
float64 velocity_covariance
geometry_msgs/PoseStamped pose
"""
UUV_DVL = """
std_msgs/Header header
geometry_msgs/Vector3 velocity
float64[9] velocity_covariance
float64 altitude
DVLBeam[] beams
"""
DS_HEADER = """
time io_time
uint64[2] source_uuid
"""
DS_DVL = """
uint8 DVL_MODE_BOTTOM=1
uint8 DVL_MODE_WATER=2
uint8 DVL_COORD_BEAM=0
uint8 DVL_COORD_INSTRUMENT=1
std_msgs/Header header
ds_core_msgs/DsHeader ds_header
float64 dvl_time
geometry_msgs/Vector3 velocity
float64[9] velocity_covar
float64 altitude
float64 course_gnd
float64 speed_gnd
uint8 num_good_beams
float32 speed_sound
geometry_msgs/Vector3[4] beam_unit_vec
float64[4] range
float32[4] range_covar
float32[4] raw_velocity
float32[4] raw_velocity_covar
uint8 velocity_mode
uint8 coordinate_mode
"""
NORTEK_DVL = """
Header header
float64 time
float64 dt1
float64 dt2
geometry_msgs/Vector3 velocity
float64 figureOfMerit
float64[4] beamDistance
float64 batteryVoltage
float64 speedSound
float64 pressure
float64 temp
"""
STRING = "std_msgs/msg/String"
#: Each family's DVL type and the definitions it needs, for ROS 1 and ROS 2 (the Water Linked
#: drivers have one package each; UUV Simulator's type as COLA2 and Stonefish copy it).
FAMILIES = {
    "marine_acoustic_msgs": ("marine_acoustic_msgs/msg/Dvl", {"marine_acoustic_msgs/msg/Dvl": MARINE_DVL}),
    "ds_sensor_msgs": ("ds_sensor_msgs/msg/Dvl", {"ds_core_msgs/msg/DsHeader": DS_HEADER, "ds_sensor_msgs/msg/Dvl": DS_DVL}),
    "waterlinked_ros1": ("waterlinked_a50_ros_driver/msg/DVL", {"waterlinked_a50_ros_driver/msg/DVLBeam": WL_BEAM,
                                                                "waterlinked_a50_ros_driver/msg/DVL": WL_DVL_ROS1}),
    "waterlinked_ros2": ("dvl_msgs/msg/DVL", {"dvl_msgs/msg/DVLBeam": WL_BEAM, "dvl_msgs/msg/DVL": WL_DVL}),
    "uuv_simulator": ("uuv_sensor_ros_plugins_msgs/msg/DVL", {"uuv_sensor_ros_plugins_msgs/msg/DVLBeam": UUV_BEAM,
                                                              "uuv_sensor_ros_plugins_msgs/msg/DVL": UUV_DVL}),
    "cola2": ("cola2_msgs/msg/DVL", {"cola2_msgs/msg/DVLBeam": UUV_BEAM, "cola2_msgs/msg/DVL": UUV_DVL}),
    "stonefish": ("stonefish_ros/msg/DVL", {"stonefish_ros/msg/DVLBeam": UUV_BEAM, "stonefish_ros/msg/DVL": UUV_DVL}),
    "nortek_dvl": ("nortek_dvl/msg/Dvl", {"nortek_dvl/msg/Dvl": NORTEK_DVL}),
    "twist": ("geometry_msgs/msg/TwistWithCovarianceStamped", {}),
}
#: Which families carry beams, and which their unit vectors.
WITH_BEAMS = {"marine_acoustic_msgs", "ds_sensor_msgs", "waterlinked_ros1", "waterlinked_ros2", "uuv_simulator", "cola2",
              "stonefish"}
WITH_UNITS = {"marine_acoustic_msgs", "ds_sensor_msgs"}
DTYPES = {"float64": np.float64, "float32": np.float32, "uint8": np.uint8, "int8": np.int8, "uint16": np.uint16,
          "int16": np.int16, "uint32": np.uint32, "int32": np.int32, "uint64": np.uint64, "int64": np.int64, "bool": np.bool_}


def zero(ts, node) -> object:
    kind, detail = node
    if kind == 1:  # BASE
        name = detail[0]
        return "" if name == "string" else (False if name == "bool" else DTYPES[name](0).item())
    if kind == 2:  # NAME
        return make(ts, detail)
    sub, n = detail
    if sub[0] == 1 and sub[1][0] != "string":
        return np.zeros(n if kind == 3 else 0, dtype=DTYPES[sub[1][0]])
    return [zero(ts, sub) for _ in range(n if kind == 3 else 0)]


def make(ts, typename: str, **values) -> object:
    """A message of ``typename`` from its definition: ``values`` where given, every other field zero."""
    fields = ts.fielddefs[typename][1]
    return ts.types[typename](**{name: values[name] if name in values else zero(ts, node) for name, node in fields})


def dvl_message(ts, family: str, t: float, v_flu: np.ndarray, beams: np.ndarray, units_flu: np.ndarray,
                bad_beam: int | None, bad_velocity: bool) -> object:
    """One ping in the family's message, an invalid beam and an invalid velocity by its conventions."""
    msgtype = FAMILIES[family][0]
    V3 = lambda v: make(ts, "geometry_msgs/msg/Vector3", x=float(v[0]), y=float(v[1]), z=float(v[2]))  # noqa: E731
    header = stamp(ts, t)
    beams = beams.copy()
    if family == "marine_acoustic_msgs":
        covar = np.where(np.arange(4) == bad_beam, -1.0, 1e-4)
        return make(ts, msgtype, header=header, velocity=V3(v_flu), velocity_covar=np.full(9, -1.0 if bad_velocity else 1e-4),
                    beam_velocities_valid=1, beam_unit_vec=[V3(u) for u in units_flu], beam_velocity=beams,
                    beam_velocity_covar=covar, altitude=12.0)
    if family == "ds_sensor_msgs":  # invalid: NaN (RDI's -32768 mm/s as the driver writes it); -1 covariance: unknown
        if bad_beam is not None:
            beams[bad_beam] = np.nan
        return make(ts, msgtype, header=header, velocity=V3(np.full(3, np.nan) if bad_velocity else v_flu),
                    velocity_covar=np.full(9, -1.0), beam_unit_vec=[V3(u) for u in units_flu], num_good_beams=4,
                    raw_velocity=beams.astype(np.float32), raw_velocity_covar=np.full(4, -1.0, np.float32), coordinate_mode=0)
    if family.startswith("waterlinked"):  # an invalid beam reads 0.0 with valid false; an invalid velocity is not 0
        beam_type = msgtype.replace("/DVL", "/DVLBeam")
        items = [make(ts, beam_type, id=i, velocity=0.0 if i == bad_beam else float(beams[i]), distance=12.0,
                      valid=i != bad_beam) for i in range(4)]
        extra = {"covariance": np.diag([1e-6, 1e-6, 4e-6]).ravel()} if family.endswith("ros2") else {}
        return make(ts, msgtype, header=header, velocity=V3(v_flu + 1.2 if bad_velocity else v_flu), fom=0.002,
                    altitude=-1.0 if bad_velocity else 12.0, beams=items, velocity_valid=not bad_velocity, form="json_v3", **extra)
    if family in ("uuv_simulator", "cola2", "stonefish"):  # -1 covariance: invalid
        beam_type = msgtype.replace("/DVL", "/DVLBeam")
        items = [make(ts, beam_type, range=12.0, velocity=float(beams[i]), velocity_covariance=-1.0 if i == bad_beam else 1e-4)
                 for i in range(4)]
        return make(ts, msgtype, header=header, velocity=V3(v_flu), altitude=12.0, beams=items,
                    velocity_covariance=np.full(9, -1.0) if bad_velocity else np.diag([1e-4] * 3).ravel())
    if family == "nortek_dvl":  # Nortek's invalid velocity: -32.768 m/s
        return make(ts, msgtype, header=header, velocity=V3(np.full(3, -32.768) if bad_velocity else v_flu), figureOfMerit=0.003)
    cov = np.zeros(36)
    cov[[0, 7, 14]] = -1.0 if bad_velocity else 1e-4
    twist = make(ts, "geometry_msgs/msg/TwistWithCovariance", twist=make(ts, "geometry_msgs/msg/Twist", linear=V3(v_flu)),
                 covariance=cov)
    return make(ts, msgtype, header=header, twist=twist)


def write_dvl_bag(path: Path, t: np.ndarray, v_frd: np.ndarray, T_frd: np.ndarray, family: str, ros1: bool,
                  bad_beam_pings: dict[int, int], bad_velocity_pings: set[int], json_topic: bool = False,
                  beam_noise: np.ndarray | None = None) -> Path:
    """A DVL-only bag at ``path`` (a file for ROS 1, an MCAP folder for ROS 2): pings at t (K,) [s]
    of the FRD velocity v (K, 3) with beams ``T v`` (plus ``beam_noise`` (K, 4)), reported as the
    family does (body FLU); ping k in ``bad_beam_pings`` with beam ``bad_beam_pings[k]`` invalid,
    those in ``bad_velocity_pings`` with the velocity invalid; with ``json_topic`` the Water Linked
    JSON reports on ``/dvl/json_data``, their time of validity 0.2 s before each stamp."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    msgtype, defs = FAMILIES[family]
    for name, text in defs.items():
        ts.register(get_types_from_msg(text, name))
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    beams = v_frd @ T_frd.T + (0.0 if beam_noise is None else beam_noise)
    writer = Writer1(path) if ros1 else Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP)
    with writer:
        dvl = writer.add_connection("/dvl", msgtype, typestore=ts)
        raw = writer.add_connection("/dvl/json_data", STRING, typestore=ts) if json_topic else None
        for k, tk in enumerate(t):
            ns = START_NS + int(round(tk * 1e9))
            msg = dvl_message(ts, family, tk, FLU @ v_frd[k], beams[k], T_frd @ FLU, bad_beam_pings.get(k),
                              k in bad_velocity_pings)
            if raw is not None:
                report = {"time": 100.0, "vx": msg.velocity.x, "vy": msg.velocity.y, "vz": msg.velocity.z, "fom": 0.002,
                          "covariance": [[1e-6, 0, 0], [0, 1e-6, 0], [0, 0, 4e-6]], "altitude": 12.0,
                          "velocity_valid": k not in bad_velocity_pings, "status": 0, "format": "json_v3", "type": "velocity",
                          "time_of_validity": (ns - 200_000_000) // 1000, "time_of_transmission": ns // 1000}
                writer.write(raw, ns - 1000, ser(make(ts, STRING, data=json.dumps(report)), STRING))
                writer.write(raw, ns - 500, ser(make(ts, STRING, data=json.dumps({"type": "position_local", "x": 1.0})), STRING))
            writer.write(dvl, ns, ser(msg, msgtype))
    return path
