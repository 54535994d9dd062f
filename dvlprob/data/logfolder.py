"""A vehicle's own logs: the ``dvlprob-log`` layout (version 1), its reader and its writer.

One folder holds one vehicle's missions::

    DIR/vehicle.json                      the layout's name and version, the DVL's beam unit
                                          vectors (FRD, in the log's beam order), its lever arm
                                          [m] and mounting [deg], the nominal rates [Hz], the
                                          geodetic origin of the vehicle's local frame
    DIR/missions/NAME/mission.json        its number, absolute start [ns since the epoch], source
    DIR/missions/NAME/imu.parquet         t, acc_x..z [m/s^2], gyro_x..z [rad/s], [roll, pitch, yaw]
    DIR/missions/NAME/dvl.parquet         t, v_x..z [m/s], [beam_1..4 [m/s], NaN: invalid]
    DIR/missions/NAME/gt.parquet          (optional) t, lat, lon [rad], alt [m], v_n..d [m/s], roll, pitch, yaw [rad]
    DIR/missions/NAME/depth.parquet       (optional) t, depth_m
    DIR/missions/NAME/fix.parquet         (optional) t, lat, lon [rad], alt [m], std_m

Frames: body FRD, navigation NED, geodetic WGS-84 (the project's, ``dvlprob.rotations``); times
``t`` are float64 seconds from the mission's ``start_ns`` (a float64 of seconds since 1970 has only
0.2 us resolution; from the start it has better than 1 ns over 11 hours). ``data.train`` and
``data.test`` name missions by name or by number. Every table is checked as A-KIT's files are
(columns, finite values, increasing times, rates); a DVL may have gaps (missing pings), an IMU
may not.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from dvlprob.data.akit import DataError, check_times, impossible_missing
from dvlprob.data.trajectory import Depth, DVLData, GroundTruth, IMUData, PositionFixes, Trajectory
from dvlprob.dvl import N_BEAMS
from dvlprob.files import atomic_write

#: The layout's name and version (``vehicle.json``); a reader refuses another.
LAYOUT, VERSION = "dvlprob-log", 1
VEHICLE_FILE, MISSION_FILE, MISSIONS = "vehicle.json", "mission.json", "missions"
#: Each stream's table and its columns: required, then optional (present or absent as a group).
BEAM_COLUMNS = [f"beam_{i + 1}" for i in range(N_BEAMS)]
COLUMNS = {
    "imu": (["t", "acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z"], ["roll", "pitch", "yaw"]),
    "dvl": (["t", "v_x", "v_y", "v_z"], BEAM_COLUMNS),
    "gt": (["t", "lat", "lon", "alt", "v_n", "v_e", "v_d", "roll", "pitch", "yaw"], []),
    "depth": (["t", "depth_m"], []),
    "fix": (["t", "lat", "lon", "alt", "std_m"], []),
}
#: Streams a mission must have; the others may be absent (a mission without GT is navigated, not scored).
REQUIRED = ("imu", "dvl")
#: Columns that may hold NaN: a missing ping or an invalid beam, an unreported fix std.
MAY_BE_NAN = {"dvl": ["v_x", "v_y", "v_z", *BEAM_COLUMNS], "fix": ["std_m"]}
#: Streams whose gaps are data (a DVL that lost bottom lock, a fix now and then); the IMU's are errors.
GAPS_ALLOWED = ("dvl", "depth", "fix")


@dataclass
class Vehicle:
    """``vehicle.json``: the DVL's geometry and installation, the nominal rates, the origin of the
    vehicle's local ENU frame (``lat_deg``, ``lon_deg``, ``alt_m``; None when none was given)."""

    beam_unit_vectors: list[list[float]] | None  # None: a DVL that logs its velocity only (Janus of dvl.beam_pitch_deg)
    lever_arm_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    mounting_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    imu_rate_hz: float = 100.0
    dvl_rate_hz: float = 1.0
    origin: dict[str, float] | None = None

    def as_json(self) -> dict:
        return {"layout": LAYOUT, "version": VERSION,
                "frames": {"body": "FRD", "navigation": "NED", "t": "s from the mission's start_ns"}, **asdict(self)}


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
    if tree.get("layout") != LAYOUT or tree.get("version") != VERSION:
        raise DataError(f"{path}: layout {tree.get('layout')!r} version {tree.get('version')!r}; this dvlprob reads "
                        f"{LAYOUT!r} version {VERSION}")
    keys = set(Vehicle.__dataclass_fields__)
    try:
        return Vehicle(**{k: v for k, v in tree.items() if k in keys})
    except TypeError as e:
        raise DataError(f"{path}: {e}") from e


def write_vehicle(root: Path, vehicle: Vehicle) -> None:
    """Write ``vehicle.json``; a folder that has one keeps it only when it describes the same DVL
    (geometry, installation, rates): one folder is one vehicle, else a DataError."""
    path = Path(root) / VEHICLE_FILE
    if path.is_file():
        old = read_vehicle(root)
        same = ((old.beam_unit_vectors is None) == (vehicle.beam_unit_vectors is None)
                and (old.beam_unit_vectors is None or np.allclose(old.beam_unit_vectors, vehicle.beam_unit_vectors, atol=1e-12))
                and np.allclose(old.lever_arm_m, vehicle.lever_arm_m) and np.allclose(old.mounting_deg, vehicle.mounting_deg)
                and (old.imu_rate_hz, old.dvl_rate_hz) == (vehicle.imu_rate_hz, vehicle.dvl_rate_hz))
        if not same:
            raise DataError(f"{path}: describes another DVL installation or rates than this mission's; a log folder "
                            "holds one vehicle (use another --out)")
        if old.origin is None and vehicle.origin is not None:
            old.origin = vehicle.origin
        vehicle = old
    Path(root).mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(vehicle.as_json(), indent=2))


def missions(root: Path | str) -> dict[str, int]:
    """The log's missions: name -> number (``mission.json``)."""
    folder = Path(root) / MISSIONS
    found = {}
    for path in sorted(folder.glob(f"*/{MISSION_FILE}")) if folder.is_dir() else []:
        found[path.parent.name] = int(json.loads(path.read_text())["number"])
    return found


def mission_number(root: Path | str, key: int | str, config_key: str = "data") -> int:
    """The number of the mission that ``key`` names (its name or its number); a DataError naming
    ``config_key`` and the log's missions otherwise."""
    index = missions(root)
    if isinstance(key, str) and key in index:
        return index[key]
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
    present = [c for c in optional if c in df.columns]
    if missing or 0 < len(present) < len(optional):
        raise DataError(f"{path}: missing column(s) {missing or sorted(set(optional) - set(present))}; found {list(df.columns)}")
    if len(df) < 2:
        raise DataError(f"{path}: {len(df)} rows, need at least 2")
    for c in df.columns:
        values = df[c].to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size and c not in MAY_BE_NAN.get(stream, []):
            raise DataError(f"{path}: row {bad[0]}: non-finite value in column {c!r} ({bad.size} such rows)")
    t = df["t"].to_numpy(dtype=float)
    if rate_hz is None:  # aiding sensors of any rate: increasing times only
        check_times(path, t, 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 1.0, gaps=True)
    else:
        check_times(path, t, rate_hz, gaps=stream in GAPS_ALLOWED)
    return df


def columns(df: pd.DataFrame, names: list[str]) -> np.ndarray:
    """The float array (N, len(names)) of ``names``."""
    return df[names].to_numpy(dtype=float)


def load_mission(root: Path | str, number: int, max_speed_mps: float | None = None) -> Trajectory:
    """Mission ``number`` of a log folder as a ``Trajectory`` (the containers every reader yields):
    a DVL sample faster than ``max_speed_mps`` is a missing ping, as on A-KIT."""
    vehicle = read_vehicle(root)
    folder = mission_folder(root, number)
    imu = read_stream(folder, "imu", vehicle.imu_rate_hz)
    dvl = read_stream(folder, "dvl", vehicle.dvl_rate_hz)
    gt, depth, fix = (read_stream(folder, s, None) for s in ("gt", "depth", "fix"))
    v, invalid = impossible_missing(dvl["t"].to_numpy(), columns(dvl, ["v_x", "v_y", "v_z"]), max_speed_mps)
    beams = columns(dvl, BEAM_COLUMNS) if BEAM_COLUMNS[0] in dvl.columns else None
    return Trajectory(
        number=number,
        imu=IMUData(t=imu["t"].to_numpy(), acc=columns(imu, ["acc_x", "acc_y", "acc_z"]),
                    gyro=columns(imu, ["gyro_x", "gyro_y", "gyro_z"]),
                    euler=columns(imu, ["roll", "pitch", "yaw"]) if "roll" in imu.columns else None),
        gt=None if gt is None else GroundTruth(t=gt["t"].to_numpy(), lat=gt["lat"].to_numpy(), lon=gt["lon"].to_numpy(),
                                              alt=gt["alt"].to_numpy(), v_ned=columns(gt, ["v_n", "v_e", "v_d"]),
                                              euler=columns(gt, ["roll", "pitch", "yaw"])),
        dvl=DVLData(t=dvl["t"].to_numpy(), v=v, beams=beams),
        invalid_dvl=invalid,
        depth=None if depth is None else Depth(depth["t"].to_numpy(), depth["depth_m"].to_numpy()),
        fixes=None if fix is None else PositionFixes(*(fix[c].to_numpy() for c in COLUMNS["fix"][0])),
        name=folder.name,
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
    imu = [traj.imu.t, traj.imu.acc, traj.imu.gyro] + ([traj.imu.euler] if traj.imu.euler is not None else [])
    out = {"imu": frame(COLUMNS["imu"][0] + (COLUMNS["imu"][1] if traj.imu.euler is not None else []), *imu)}
    dvl = [traj.dvl.t, traj.dvl.v] + ([traj.dvl.beams] if traj.dvl.beams is not None else [])
    out["dvl"] = frame(COLUMNS["dvl"][0] + (BEAM_COLUMNS if traj.dvl.beams is not None else []), *dvl)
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
                  summary: dict | None = None) -> int:
    """Write a trajectory as mission ``name`` of the log folder ``root`` (whose ``vehicle.json`` is
    written first), numbered ``traj.number`` if no other mission has it, else the next free number;
    its tables, then ``mission.json`` (a mission without it is not listed: an interrupted write
    leaves no half mission). Returns the mission's number."""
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
                                   "streams": summary or {}}, indent=2))
    return number
