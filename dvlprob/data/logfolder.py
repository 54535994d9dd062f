"""A vehicle's own logs: the ``dvlprob-log`` layout (version 2), its reader and its writer.

One folder holds one vehicle's missions::

    DIR/vehicle.json                      the layout's name and version, and the vehicle: the DVL's
                                          beam unit vectors (FRD, in the log's beam order) and where
                                          they came from, its lever arm [m] and mounting [deg]
    DIR/missions/NAME/mission.json        its number, name, absolute start [ns since the epoch],
                                          source bags, streams, the rates measured from its stamps
                                          [Hz] and the geodetic origin of its local ENU frame
    DIR/missions/NAME/imu.parquet         (absent in a DVL-only log) t, acc_x..z [m/s^2], gyro_x..z
                                          [rad/s], [roll, pitch, yaw]
    DIR/missions/NAME/dvl.parquet         t, v_x..z [m/s], [beam_1..4 [m/s], NaN: invalid], [cov_1..9
                                          [(m/s)^2] the DVL's own, row-major], [fom [m/s]],
                                          [altitude [m]], [t_validity [s]]
    DIR/missions/NAME/gt.parquet          (optional) t, lat, lon [rad], alt [m], v_n..d [m/s], roll, pitch, yaw [rad]
    DIR/missions/NAME/depth.parquet       (optional) t, depth_m
    DIR/missions/NAME/fix.parquet         (optional) t, lat, lon [rad], alt [m], std_m

Frames: body FRD, navigation NED, geodetic WGS-84 (the project's, ``dvlprob.rotations``); times
``t`` are float64 seconds from the mission's ``start_ns`` (a float64 of seconds since 1970 has only
0.2 us resolution; from the start it has better than 1 ns over 11 hours). ``data.train`` and
``data.test`` name missions by name (a name wins: a mission named ``10`` is ``10``) or by import
number. Every table is checked as A-KIT's files are (columns, finite values, increasing times,
the mission's rates); a DVL may have gaps (missing pings), an IMU may not. A version 1 folder
(the rates and the origin in ``vehicle.json``) still reads.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from dvlprob.data.akit import check_times, impossible_missing
from dvlprob.core import DataError
from dvlprob.data.trajectory import Depth, DVLData, GroundTruth, IMUData, PositionFixes, Recording, Trajectory
from dvlprob.dvl import N_BEAMS
from dvlprob.files import atomic_write

#: The layout's name and version (``vehicle.json``), and the versions a reader takes.
LAYOUT, VERSION, READS = "dvlprob-log", 2, (1, 2)
VEHICLE_FILE, MISSION_FILE, MISSIONS = "vehicle.json", "mission.json", "missions"
#: Each stream's table and its columns: required, then optional groups (each present or absent whole).
BEAM_COLUMNS = [f"beam_{i + 1}" for i in range(N_BEAMS)]
COV_COLUMNS = [f"cov_{i + 1}" for i in range(9)]
DVL_EXTRAS = {"covariance": COV_COLUMNS, "fom": ["fom"], "altitude": ["altitude"], "t_validity": ["t_validity"]}
COLUMNS = {
    "imu": (["t", "acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z"], [["roll", "pitch", "yaw"]]),
    "dvl": (["t", "v_x", "v_y", "v_z"], [BEAM_COLUMNS, *DVL_EXTRAS.values()]),
    "gt": (["t", "lat", "lon", "alt", "v_n", "v_e", "v_d", "roll", "pitch", "yaw"], []),
    "depth": (["t", "depth_m"], []),
    "fix": (["t", "lat", "lon", "alt", "std_m"], []),
}
#: Streams a mission must have; the others may be absent (a mission without GT is navigated, not
#: scored; one without an IMU is checked, not navigated).
REQUIRED = ("dvl",)
#: Columns that may hold NaN: a missing ping or an invalid beam, what the DVL did not report, an
#: unreported fix std.
MAY_BE_NAN = {"dvl": ["v_x", "v_y", "v_z", *BEAM_COLUMNS, *sum(DVL_EXTRAS.values(), [])], "fix": ["std_m"]}
#: Rows a table needs (an interval, for its rate); one fix is enough (the start of a mission without GT).
MIN_ROWS = {"fix": 1}
#: Streams whose gaps are data (a DVL that lost bottom lock, a fix now and then); the IMU's are errors.
GAPS_ALLOWED = ("dvl", "depth", "fix")


@dataclass
class Vehicle:
    """``vehicle.json``: the DVL's geometry (``beam_geometry``: from its ``message``s, ``given``
    to import-log, ``fitted`` on its beams, or ``none``) and installation. A version 1 file's
    rates and origin are kept as ``legacy``: its missions' defaults."""

    beam_unit_vectors: list[list[float]] | None  # None: a DVL that logs its velocity only (Janus of dvl.beam_pitch_deg)
    lever_arm_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    mounting_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    beam_geometry: str = "given"
    legacy: dict = field(default_factory=dict)

    def as_json(self) -> dict:
        tree = {k: v for k, v in asdict(self).items() if k != "legacy"}
        return {"layout": LAYOUT, "version": VERSION,
                "frames": {"body": "FRD", "navigation": "NED", "t": "s from the mission's start_ns"}, **tree}


def is_log(root: Path) -> bool:
    """Whether ``root`` is a log folder (it has a ``vehicle.json``)."""
    return (Path(root) / VEHICLE_FILE).is_file()


def read_vehicle(root: Path | str) -> Vehicle:
    """The vehicle file of a log folder; a DataError naming it when it is missing or of another layout."""
    path = Path(root) / VEHICLE_FILE
    if not path.is_file():
        raise DataError(f"{path}: not found (a log folder is made by dvlprob import-log or export-log)")
    try:
        tree = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise DataError(f"{path}: not JSON ({e})") from e
    if tree.get("layout") != LAYOUT or tree.get("version") not in READS:
        raise DataError(f"{path}: layout {tree.get('layout')!r} version {tree.get('version')!r}; this dvlprob reads "
                        f"{LAYOUT!r} versions {', '.join(map(str, READS))}")
    keys = set(Vehicle.__dataclass_fields__) - {"legacy"}
    legacy = {k: tree[k] for k in ("imu_rate_hz", "dvl_rate_hz", "origin") if k in tree}
    try:
        return Vehicle(**{k: v for k, v in tree.items() if k in keys}, legacy=legacy)
    except TypeError as e:
        raise DataError(f"{path}: {e}") from e


def write_vehicle(root: Path, vehicle: Vehicle) -> None:
    """Write ``vehicle.json``; a folder that has one keeps it only when it describes the same DVL
    (geometry, installation): one folder is one vehicle, else a DataError. A fitted geometry is
    replaced by a newer fit (pooled over more missions) or by unit vectors given or carried by the
    messages; a version 1 file is written as version 2."""
    path = Path(root) / VEHICLE_FILE
    if path.is_file():
        old = read_vehicle(root)
        refit = old.beam_geometry == "fitted"  # a fit gives way to a newer fit, or to vectors given or carried
        same = ((old.beam_unit_vectors is None) == (vehicle.beam_unit_vectors is None)
                and (refit or old.beam_unit_vectors is None
                     or np.allclose(old.beam_unit_vectors, vehicle.beam_unit_vectors, atol=1e-12))
                and np.allclose(old.lever_arm_m, vehicle.lever_arm_m) and np.allclose(old.mounting_deg, vehicle.mounting_deg))
        if not same:
            raise DataError(f"{path}: describes another DVL geometry or installation than this mission's; a log folder "
                            "holds one vehicle (use another --out)")
        if old.legacy:  # a version 1 folder: its missions keep the rates and origin it gave them
            for name in missions(root):
                legacy_mission(Path(root) / MISSIONS / name / MISSION_FILE, old.legacy)
        vehicle = Vehicle(vehicle.beam_unit_vectors if refit else old.beam_unit_vectors, old.lever_arm_m,
                          old.mounting_deg, vehicle.beam_geometry if refit else old.beam_geometry)
    Path(root).mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(vehicle.as_json(), indent=2))


def with_legacy(tree: dict, legacy: dict) -> dict:
    """A mission file's tree with the rates and origin of a version 1 vehicle file where it has none."""
    if "rates" not in tree:
        tree = {**tree, "rates": {"imu": legacy.get("imu_rate_hz"), "dvl": legacy.get("dvl_rate_hz")},
                "origin": legacy.get("origin")}
    return tree


def legacy_mission(path: Path, legacy: dict) -> None:
    """A version 1 mission file given the rates and origin its vehicle file held."""
    tree = json.loads(path.read_text())
    if "rates" not in tree:
        tree = with_legacy(tree, legacy)
        with atomic_write(path) as tmp:
            tmp.write_text(json.dumps(tree, indent=2))


def mission_info(root: Path | str, number: int) -> dict:
    """Mission ``number``'s ``mission.json``, with its rates [Hz] (``rates``: imu, dvl) and origin
    (from a version 1 vehicle file where the mission has none)."""
    tree = json.loads((mission_folder(root, number) / MISSION_FILE).read_text())
    return tree if "rates" in tree else with_legacy(tree, read_vehicle(root).legacy)


def missions(root: Path | str) -> dict[str, int]:
    """The log's missions: name -> number (``mission.json``)."""
    folder = Path(root) / MISSIONS
    found = {}
    for path in sorted(folder.glob(f"*/{MISSION_FILE}")) if folder.is_dir() else []:
        found[path.parent.name] = int(json.loads(path.read_text())["number"])
    return found


def mission_number(root: Path | str, key: int | str, config_key: str = "data") -> int:
    """The number of the mission that ``key`` names: its name (which wins: ``10`` is the mission
    named 10, whatever its number), else its import number; a DataError naming ``config_key`` and
    the log's missions otherwise."""
    index = missions(root)
    if str(key) in index:
        return index[str(key)]
    if isinstance(key, int) and key in index.values():
        return key
    listed = ", ".join(f"{name} ({n})" for name, n in index.items()) or "none"
    raise DataError(f"{config_key}: mission {key!r} is not in {root} (missions: {listed})")


def mission_folder(root: Path | str, number: int) -> Path:
    """The folder of mission ``number``."""
    for name, n in missions(root).items():
        if n == number:
            return Path(root) / MISSIONS / name
    raise DataError(f"{root}: no mission numbered {number}")


def mission_files(root: Path | str, number: int) -> list[Path]:
    """Mission ``number``'s files (its tables and ``mission.json``) and the vehicle file: what its
    content is (``run.store.data_key``)."""
    folder = mission_folder(root, number)
    return [Path(root) / VEHICLE_FILE, folder / MISSION_FILE, *sorted(folder.glob("*.parquet"))]


def read_stream(folder: Path, stream: str, rate_hz: float | None) -> pd.DataFrame | None:
    """One stream's table, checked (columns, finite values but where ``MAY_BE_NAN``, times, the
    rate when ``rate_hz``); None when a stream that may be absent is."""
    path = folder / f"{stream}.parquet"
    if not path.is_file():
        if stream in REQUIRED:
            raise DataError(f"{path}: not found (a mission needs {' and '.join(REQUIRED)})")
        return None
    try:
        df = pd.read_parquet(path)
    except Exception as e:  # pyarrow's errors for a truncated or foreign file
        raise DataError(f"{path}: cannot read Parquet: {e}") from e
    required, optional = COLUMNS[stream]
    missing = [c for c in required if c not in df.columns]
    for group in optional:
        present = [c for c in group if c in df.columns]
        if 0 < len(present) < len(group):
            missing += sorted(set(group) - set(present))
    if missing:
        raise DataError(f"{path}: missing column(s) {missing}; found {list(df.columns)}")
    if len(df) < MIN_ROWS.get(stream, 2):
        raise DataError(f"{path}: {len(df)} rows, need at least {MIN_ROWS.get(stream, 2)}")
    for c in df.columns:
        values = df[c].to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size and c not in MAY_BE_NAN.get(stream, []):
            raise DataError(f"{path}: row {bad[0]}: non-finite value in column {c!r} ({bad.size} such rows)")
    t = df["t"].to_numpy(dtype=float)
    if len(t) < 2:
        return df
    if rate_hz is None:  # aiding sensors of any rate: increasing times only
        check_times(path, t, 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 1.0, gaps=True)
    else:
        check_times(path, t, rate_hz, gaps=stream in GAPS_ALLOWED)
    return df


def columns(df: pd.DataFrame, names: list[str]) -> np.ndarray:
    """The float array (N, len(names)) of ``names``."""
    return df[names].to_numpy(dtype=float)


def recording(info: dict) -> Recording:
    """A mission's ``Recording`` from its ``mission.json``: its ``start_ns``, its ENU ``origin`` and
    the frames of its messages (``streams``): the world's from its GT odometry's header, the body's
    from that odometry's child frame or the IMU's header; REP-105's ``odom`` and ``base_link``
    where it names none (or names one frame for both)."""
    streams, default = info.get("streams") or {}, Recording()
    gt, imu = streams.get("gt", {}), streams.get("imu", {})
    world = gt.get("frame_id") or default.world_frame
    body = gt.get("child_frame_id") or imu.get("frame_id") or default.body_frame
    if world == body:
        world, body = default.world_frame, body if body != default.world_frame else default.body_frame
    origin = info.get("origin")
    return Recording(int(info.get("start_ns", 0)),
                     None if not origin else (float(origin["lat_deg"]), float(origin["lon_deg"]), float(origin["alt_m"])),
                     world, body)


def load_mission(root: Path | str, number: int, max_speed_mps: float | None = None) -> Trajectory:
    """Mission ``number`` of a log folder as a ``Trajectory`` (the containers every reader yields):
    a DVL sample faster than ``max_speed_mps`` is a missing ping, as on A-KIT."""
    folder = mission_folder(root, number)
    info = mission_info(root, number)
    rates = info["rates"]
    imu = read_stream(folder, "imu", rates.get("imu"))
    dvl = read_stream(folder, "dvl", rates.get("dvl"))
    gt, depth, fix = (read_stream(folder, s, None) for s in ("gt", "depth", "fix"))
    v, invalid = impossible_missing(dvl["t"].to_numpy(), columns(dvl, ["v_x", "v_y", "v_z"]), max_speed_mps)
    extras = {k: columns(dvl, c) if c[0] in dvl.columns else None for k, c in DVL_EXTRAS.items()}
    if extras["covariance"] is not None:
        extras["covariance"] = extras["covariance"].reshape(-1, 3, 3)
    extras = {k: (x[:, 0] if x is not None and x.ndim == 2 and x.shape[1] == 1 else x) for k, x in extras.items()}
    return Trajectory(
        number=number,
        imu=None if imu is None else IMUData(t=imu["t"].to_numpy(), acc=columns(imu, ["acc_x", "acc_y", "acc_z"]),
                                             gyro=columns(imu, ["gyro_x", "gyro_y", "gyro_z"]),
                                             euler=columns(imu, ["roll", "pitch", "yaw"]) if "roll" in imu.columns else None),
        gt=None if gt is None else GroundTruth(t=gt["t"].to_numpy(), lat=gt["lat"].to_numpy(), lon=gt["lon"].to_numpy(),
                                              alt=gt["alt"].to_numpy(), v_ned=columns(gt, ["v_n", "v_e", "v_d"]),
                                              euler=columns(gt, ["roll", "pitch", "yaw"])),
        dvl=DVLData(t=dvl["t"].to_numpy(), v=v, beams=columns(dvl, BEAM_COLUMNS) if BEAM_COLUMNS[0] in dvl.columns else None,
                    **extras),
        invalid_dvl=invalid,
        depth=None if depth is None else Depth(depth["t"].to_numpy(), depth["depth_m"].to_numpy()),
        fixes=None if fix is None else PositionFixes(*(fix[c].to_numpy() for c in COLUMNS["fix"][0])),
        name=folder.name,
        recording=recording(info),
    )


def mission_span(root: Path | str, number: int) -> tuple[float, float]:
    """Mission ``number``'s DVL span [s] from its table's ``t`` column alone."""
    path = mission_folder(root, number) / "dvl.parquet"
    if not path.is_file():
        raise DataError(f"{path}: not found")
    t = pd.read_parquet(path, columns=["t"])["t"].to_numpy()
    return float(t[0]), float(t[-1])


def tables(traj: Trajectory) -> dict[str, pd.DataFrame]:
    """A trajectory's tables in the layout (the streams it has)."""
    frame = lambda names, *arrays: pd.DataFrame(np.column_stack(arrays), columns=names)  # noqa: E731
    out = {}
    if traj.imu is not None:
        imu = [traj.imu.t, traj.imu.acc, traj.imu.gyro] + ([traj.imu.euler] if traj.imu.euler is not None else [])
        out["imu"] = frame(COLUMNS["imu"][0] + (COLUMNS["imu"][1][0] if traj.imu.euler is not None else []), *imu)
    d = traj.dvl
    groups = [(BEAM_COLUMNS, d.beams)] + [(c, getattr(d, k)) for k, c in DVL_EXTRAS.items()]
    groups = [(c, x.reshape(len(d.t), -1)) for c, x in groups if x is not None]
    out["dvl"] = frame(COLUMNS["dvl"][0] + sum((c for c, _ in groups), []), d.t, d.v, *(x for _, x in groups))
    if traj.gt is not None:
        g = traj.gt
        out["gt"] = frame(COLUMNS["gt"][0], g.t, g.lat, g.lon, g.alt, g.v_ned, g.euler)
    if traj.depth is not None:
        out["depth"] = frame(COLUMNS["depth"][0], traj.depth.t, traj.depth.depth)
    if traj.fixes is not None:
        f = traj.fixes
        out["fix"] = frame(COLUMNS["fix"][0], f.t, f.lat, f.lon, f.alt, f.std)
    return out


def write_mission(root: Path | str, name: str, traj: Trajectory, start_ns: int, source: str,
                  summary: dict | None = None, rates: dict[str, float] | None = None,
                  origin: dict[str, float] | None = None) -> int:
    """Write a trajectory as mission ``name`` of the log folder ``root`` (whose ``vehicle.json`` is
    written first), numbered ``traj.number`` if no other mission has it, else the next free number;
    its tables, then ``mission.json`` with its ``rates`` [Hz] (``imu``, ``dvl``; measured from its
    stamps) and ENU ``origin`` (a mission without it is not listed: an interrupted write leaves no
    half mission). Returns the mission's number."""
    root = Path(root)
    index = missions(root)
    index.pop(name, None)  # a mission written again keeps its name
    number = traj.number if traj.number not in index.values() else max(index.values()) + 1
    folder = root / MISSIONS / name
    folder.mkdir(parents=True, exist_ok=True)
    (folder / MISSION_FILE).unlink(missing_ok=True)
    for old in folder.glob("*.parquet"):
        old.unlink()
    for stream, df in tables(traj).items():
        df.to_parquet(folder / f"{stream}.parquet", index=False)
    with atomic_write(folder / MISSION_FILE) as tmp:
        tmp.write_text(json.dumps({"number": number, "name": name, "start_ns": int(start_ns), "source": source,
                                   "rates": rates or {}, "origin": origin, "streams": summary or {}}, indent=2))
    return number
