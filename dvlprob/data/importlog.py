"""``dvlprob import-log BAG [BAG ...]``: a mission of a vehicle's log folder from its ROS bags
(``dvlprob.data.bag`` reads the streams), written as ``dvlprob.data.logfolder`` lays it out.

Frames follow REP-103/105: body FLU, world ENU, unless ``--frame KIND=frd`` / ``--world
KIND=ned`` names another convention for a stream. Everything is turned exactly into the project's
FRD body and NED navigation frames (a 180 deg turn about x for the body, the swap of x and y and
the flip of z for the world), and ENU positions from the ``--origin`` into WGS-84 geodetic ones
with pymap3d.

The DVL's beam geometry comes from its messages' unit vectors, else ``--beam-unit-vectors``, else a
fit of its beams to its velocity pooled over the vehicle's missions (``dvlprob.dvl_report``); the
fit is printed, and a given geometry 1 deg off it, or fitted beams that point up (a wrong frame),
is warned of. A log with a DVL and no IMU is a mission to check, not to navigate.
"""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dvlprob.data import logfolder, wljson
from dvlprob.core import GAP_FACTOR, DataError
from dvlprob.data.bag import KINDS, Stream, read_streams
from dvlprob.data.dvlmsg import NAMES
from dvlprob.data.rosmsg import NS, Frames
from dvlprob.data.trajectory import Depth, DVLData, GroundTruth, IMUData, PositionFixes, Trajectory
from dvlprob.dvl import N_BEAMS, UNIT_TOLERANCE
from dvlprob.dvl_report import BeamGeometry, angle_deg, fit_beam_geometry
from dvlprob.rotations import euler_to_dcm

log = logging.getLogger(__name__)

#: Exit status for bad input (as the app's).
EXIT_BAD_INPUT = 2
#: Seawater density [kg/m^3] and the standard atmosphere [Pa] (defaults of --water-density,
#: --air-pressure), standard gravity [m/s^2] (CGPM 1901): depth = (p - p_air) / (rho g).
SEAWATER_DENSITY, STANDARD_ATMOSPHERE_PA, STANDARD_GRAVITY = 1025.0, 101325.0, 9.80665
#: A given beam geometry this far from the one fitted on the log is warned of [deg].
GEOMETRY_WARNING_DEG = 1.0
#: ``--dvl-stamp``: the header stamp, or the DVL's own time of validity (Water Linked JSON).
DVL_STAMPS = ("header", "validity")


@dataclass
class Options:
    """import-log's options (``parse``) and the problems found in them (``problems``)."""

    bags: list[Path]
    out: Path
    mission: str
    topics: dict[str, str]
    frames: dict[str, Frames]
    origin: tuple[float, float, float] | None
    water_density: float
    air_pressure: float
    lever_arm: list[float]
    mounting: list[float]
    beam_unit_vectors: list[list[float]] | None
    fields: dict[str, str] = field(default_factory=dict)
    dvl_stamp: str = "header"
    problems: list[str] = field(default_factory=list)


def floats(text: str, n: int, option: str, problems: list[str]) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n:
        problems.append(f"{option}: expected {n} comma-separated numbers, got {text!r}")
        return [0.0] * n
    return values


def parse(args: list[str]) -> Options:
    """import-log's arguments, every problem with ``--topic``, ``--field``, ``--frame`` and the
    numbers collected in ``Options.problems`` (read_streams adds the bags' and raises them all)."""
    p = argparse.ArgumentParser(prog="dvlprob import-log", description="A mission of a log folder from its ROS bags "
                                "(docs/own_vehicle.md).")
    p.add_argument("bags", type=Path, nargs="+", help="ROS 1 .bag files or ROS 2 bag folders (sqlite3 or MCAP)")
    p.add_argument("--out", type=Path, required=True, help="the log folder (made if missing)")
    p.add_argument("--mission", required=True, help="the mission's name in the log folder")
    p.add_argument("--topic", action="append", default=[], metavar="KIND=TOPIC",
                   help=f"a stream's topic; KIND one of {', '.join(KINDS)} (dvl required)")
    p.add_argument("--field", action="append", default=[], metavar="dvl.NAME=PATH",
                   help=f"a DVL field for a type that matches no family; NAME one of {', '.join(NAMES)}")
    p.add_argument("--frame", action="append", default=[], metavar="KIND=flu|frd", help="a stream's body frame (default flu)")
    p.add_argument("--world", action="append", default=[], metavar="KIND=enu|ned", help="a stream's world frame (default enu)")
    p.add_argument("--origin", metavar="LAT_DEG,LON_DEG,ALT_M", help="the geodetic origin of the local ENU frame")
    p.add_argument("--water-density", type=float, default=SEAWATER_DENSITY, help="[kg/m^3], for depth from pressure")
    p.add_argument("--air-pressure", type=float, default=STANDARD_ATMOSPHERE_PA, help="[Pa], for depth from pressure")
    p.add_argument("--lever-arm", default="0,0,0", metavar="X,Y,Z", help="the DVL's position from the IMU, body FRD [m]")
    p.add_argument("--mounting", default="0,0,0", metavar="R,P,Y", help="the DVL frame's roll, pitch, yaw in the body [deg]")
    p.add_argument("--beam-unit-vectors", metavar="X,Y,Z;...", help="the beams' unit vectors (FRD) when the DVL message has none")
    p.add_argument("--dvl-stamp", default="header", choices=DVL_STAMPS, help="a ping's time: its header stamp, or the "
                   "DVL's time_of_validity from --topic dvl_json")
    try:
        a = p.parse_args(args)
    except SystemExit as e:
        if e.code == 0:  # --help
            raise
        raise DataError("import-log: bad arguments (see dvlprob import-log --help)") from None
    problems: list[str] = []
    topics = {}
    for item in a.topic:
        kind, _, topic = item.partition("=")
        if kind not in KINDS or not topic:
            problems.append(f"--topic {item}: KIND=TOPIC with KIND one of {', '.join(KINDS)}")
        else:
            topics[kind] = topic
    if "dvl" not in topics:
        problems.append("--topic: dvl required (--topic dvl=/topic)")
    if a.dvl_stamp == "validity" and "dvl_json" not in topics:
        problems.append("--dvl-stamp validity: needs the DVL's JSON reports (--topic dvl_json=/topic)")
    fields = {}
    for item in a.field:
        name, _, path = item.partition("=")
        if not name.startswith("dvl.") or name[4:] not in NAMES or not path:
            problems.append(f"--field {item}: dvl.NAME=PATH with NAME one of {', '.join(NAMES)}")
        else:
            fields[name[4:]] = path
    frames: dict[str, Frames] = {}
    for option, values, attr in (("--frame", a.frame, "body"), ("--world", a.world, "world")):
        allowed = ("flu", "frd") if attr == "body" else ("enu", "ned")
        for item in values:
            kind, _, conv = item.partition("=")
            if kind not in KINDS or conv.lower() not in allowed:
                problems.append(f"{option} {item}: KIND={'|'.join(allowed)} with KIND one of {', '.join(KINDS)}")
                continue
            old = frames.get(kind, Frames())
            frames[kind] = Frames(**{"body": old.body, "world": old.world, attr: conv.lower()})
    units = None
    if a.beam_unit_vectors:
        units = [floats(r, 3, "--beam-unit-vectors", problems) for r in a.beam_unit_vectors.split(";")]
        norms = np.linalg.norm(np.asarray(units, dtype=float), axis=1)
        if len(units) != N_BEAMS:
            problems.append(f"--beam-unit-vectors: {N_BEAMS} rows X,Y,Z separated by ';', got {len(units)}")
        elif np.abs(norms - 1.0).max() > UNIT_TOLERANCE:
            problems.append(f"--beam-unit-vectors: every row must be a unit vector, norms {np.round(norms, 6).tolist()}")
    return Options(a.bags, a.out, a.mission, topics, frames,
                   tuple(floats(a.origin, 3, "--origin", problems)) if a.origin else None, a.water_density,
                   a.air_pressure, floats(a.lever_arm, 3, "--lever-arm", problems),
                   floats(a.mounting, 3, "--mounting", problems), units, fields, a.dvl_stamp, problems)


def joined_json(dvl: Stream, reports: Stream | None, stamp: str) -> tuple[Stream, int]:
    """The DVL stream with its Water Linked JSON reports joined (``wljson.join``): the covariance,
    FOM and altitude where the message has none, the time of validity; with ``stamp="validity"``
    that time as each ping's stamp, the pings without one dropped (their count returned)."""
    values = dict(dvl.values)
    values["validity_us"] = np.full(len(dvl.stamps), -1.0)
    if reports is None:
        return dvl, 0
    idx = wljson.join(dvl.record, dvl.values["v_raw"], reports.record, reports.values["v"])
    hit = idx >= 0
    for key in ("cov", "fom", "altitude", "validity_us"):
        own = values[key]
        theirs = reports.values[key][np.maximum(idx, 0)]
        missing = ~np.isfinite(own) if key != "validity_us" else np.ones(own.shape, bool)
        values[key] = np.where(hit.reshape(-1, *[1] * (own.ndim - 1)) & missing, theirs, own)
    dropped, stamps, record = 0, dvl.stamps, dvl.record
    if stamp == "validity":
        ok = values["validity_us"] > 0
        dropped = int(np.count_nonzero(~ok))
        keep = np.flatnonzero(ok)[np.argsort(values["validity_us"][ok], kind="stable")]
        values, record = {k: v[keep] for k, v in values.items()}, record[keep]
        stamps = values["validity_us"].astype(np.int64) * wljson.NS_PER_US
    return replace(dvl, stamps=stamps, values=values, record=record), dropped


def mission(streams: dict[str, Stream], opts: Options) -> tuple[Trajectory, int, np.ndarray | None]:
    """The mission's ``Trajectory`` (times from its first stamp), its start [ns] and the beam unit
    vectors its DVL messages carry (FRD), if any."""
    start = int(min(s.stamps[0] for k, s in streams.items() if k != "dvl_json"))
    sec = lambda s: (s - start) / NS  # noqa: E731  int64 difference first: no float64 of 1.7e9 s
    frames = lambda kind: opts.frames.get(kind, Frames())  # noqa: E731
    imu_data = None
    if "imu" in streams:
        imu = streams["imu"]
        # REP-145: an orientation covariance of -1 (or a zero quaternion) says the IMU gives no orientation
        has_orientation = bool(np.all(imu.values["q_cov0"] != -1) and np.all(np.linalg.norm(imu.values["q"], axis=1) > 0))
        imu_data = IMUData(t=sec(imu.stamps), acc=frames("imu").vector(imu.values["acc"]),
                           gyro=frames("imu").vector(imu.values["gyro"]),
                           euler=frames("imu").attitude(imu.values["q"]) if has_orientation else None)
    dvl = streams["dvl"]
    units = dvl.values["units"]
    found = np.isfinite(units).all(axis=(1, 2))
    T = frames("dvl").vector(units[np.flatnonzero(found)[0]]) if found.any() else None
    beams = dvl.values["beams"]
    filled = np.isfinite(beams).any() and not (np.nan_to_num(beams) == 0).all()  # UUV Simulator leaves them 0
    C = frames("dvl").vector(np.eye(3))  # a covariance into FRD: C S C^T
    cov = dvl.values["cov"].reshape(-1, 3, 3)
    validity = dvl.values.get("validity_us", np.full(len(dvl.stamps), -1.0))
    dvl_data = DVLData(t=sec(dvl.stamps), v=frames("dvl").vector(dvl.values["v"]), beams=beams if filled else None,
                       covariance=C @ cov @ C.T if np.isfinite(cov).any() else None,
                       fom=dvl.values["fom"] if np.isfinite(dvl.values["fom"]).any() else None,
                       altitude=dvl.values["altitude"] if np.isfinite(dvl.values["altitude"]).any() else None,
                       t_validity=np.where(validity > 0, (validity.astype(np.int64) * wljson.NS_PER_US - start) / NS, np.nan)
                       if (validity > 0).any() else None)
    gt = None
    if "gt" in streams:
        g = streams["gt"]
        pos = frames("gt").position(g.values["p"], opts.origin, g.topic)
        euler = frames("gt").attitude(g.values["q"])
        v_ned = np.einsum("kij,kj->ki", euler_to_dcm(euler), frames("gt").vector(g.values["v"]))
        gt = GroundTruth(t=sec(g.stamps), lat=pos[:, 0], lon=pos[:, 1], alt=pos[:, 2], v_ned=v_ned, euler=euler)
    depth = None
    if "depth" in streams:
        d = streams["depth"]
        depth = Depth(sec(d.stamps), (d.values["pressure"] - opts.air_pressure) / (opts.water_density * STANDARD_GRAVITY))
    fixes = None
    if "fix" in streams:
        f = streams["fix"]
        if "geodetic" in f.values:
            g = f.values["geodetic"]
            pos = np.column_stack([np.deg2rad(g[:, 0]), np.deg2rad(g[:, 1]), g[:, 2]])
        else:
            pos = frames("fix").position(f.values["p"], opts.origin, f.topic)
        fixes = PositionFixes(sec(f.stamps), pos[:, 0], pos[:, 1], pos[:, 2], f.values["std"])
    traj = Trajectory(number=1, imu=imu_data, gt=gt, dvl=dvl_data, depth=depth, fixes=fixes, name=opts.mission)
    return traj, start, T


def pooled_geometry(out: Path, mission_name: str, dvl: DVLData) -> BeamGeometry | None:
    """The beam geometry fitted on this mission's DVL and every other mission's of the log folder."""
    v, beams = [dvl.v], [dvl.beams]
    for name in logfolder.missions(out) if logfolder.is_log(out) else {}:
        path = out / logfolder.MISSIONS / name / "dvl.parquet"
        if name != mission_name and path.is_file():
            df = pd.read_parquet(path)
            if logfolder.BEAM_COLUMNS[0] in df.columns:
                v.append(df[["v_x", "v_y", "v_z"]].to_numpy(float))
                beams.append(df[logfolder.BEAM_COLUMNS].to_numpy(float))
    return fit_beam_geometry(np.concatenate(v), np.concatenate(beams))


def beam_geometry(traj: Trajectory, carried: np.ndarray | None, opts: Options) -> tuple[list | None, str, list[str]]:
    """The vehicle's beam unit vectors (FRD), where they came from (``message``, ``given``,
    ``fitted``) and the warnings (the module's docstring)."""
    warnings: list[str] = []
    fit = pooled_geometry(opts.out, opts.mission, traj.dvl) if traj.dvl.beams is not None else None
    if fit is not None:
        print("beam geometry fitted on the DVL's velocity and beams (dvlprob.dvl_report), pooled over the vehicle's missions:")
        print(fit.table())
        if (fit.T[:, 2] < 0).any():
            warnings.append(f"the fitted beams {[int(i) + 1 for i in np.flatnonzero(fit.T[:, 2] < 0)]} point up (z < 0 in FRD): "
                            "the DVL's frame is not the one assumed (--frame dvl=flu|frd)")
    if traj.dvl.beams is None:
        return None, "none", warnings
    T, source = (carried, "message") if carried is not None else (opts.beam_unit_vectors, "given")
    if T is None:
        if fit is None:
            raise DataError(f"--topic dvl={opts.topics['dvl']}: the DVL's messages carry beam velocities but not the "
                            "beams' geometry, and too few valid pings fit it: give --beam-unit-vectors X,Y,Z;X,Y,Z;X,Y,Z;"
                            "X,Y,Z (FRD, in the message's beam order)")
        return fit.T.tolist(), "fitted", warnings
    if fit is not None:
        off = angle_deg(np.asarray(T, dtype=float), fit.T)
        if off.max() > GEOMETRY_WARNING_DEG:
            warnings.append(f"the {source} beam unit vectors are {', '.join(f'{x:.2f}' for x in off)} deg from the ones "
                            f"fitted on the log (more than {GEOMETRY_WARNING_DEG} deg)")
    return [list(map(float, r)) for r in T], source, warnings


def rate(stamps: np.ndarray) -> float:
    """A stream's rate [Hz]: one over its median interval, to 6 significant digits."""
    return float(f"{NS / float(np.median(np.diff(stamps))):.6g}") if len(stamps) > 1 else 0.0


def summary(streams: dict[str, Stream]) -> dict[str, dict[str, Any]]:
    """Per stream: its bags, count, rate, span, gaps, repeats, reordered messages, invalid beams."""
    out = {}
    for kind, s in streams.items():
        dt = np.diff(s.stamps)  # a gap: an interval longer than GAP_FACTOR median ones (as A-KIT's reader)
        gaps = int(np.count_nonzero(dt > GAP_FACTOR * np.median(dt))) if len(dt) else 0
        beams = s.values.get("beams")
        out[kind] = {"topic": s.topic, "type": s.msgtype, "bags": s.bags, "count": int(len(s.stamps)),
                     "rate_hz": rate(s.stamps), "span_s": float((s.stamps[-1] - s.stamps[0]) / NS), "gaps": gaps,
                     "repeats": s.repeats, "reordered": s.reordered,
                     "invalid_beams": int(np.count_nonzero(~np.isfinite(beams))) if beams is not None and
                     np.isfinite(beams).any() else 0}
        if s.family:
            out[kind]["family"] = s.family
        out[kind] |= {k: v for k, v in (("frame_id", s.frame_id), ("child_frame_id", s.child_frame_id)) if v}
    return out


def summary_table(rows: dict[str, dict[str, Any]]) -> str:
    head = f"{'stream':>8} {'topic':>18} {'count':>9} {'rate_hz':>8} {'span_s':>9} {'gaps':>5} {'repeats':>7} " \
           f"{'reordered':>9} {'invalid_beams':>13}  bag"
    lines = [head] + [f"{k:>8} {r['topic']:>18} {r['count']:>9} {r['rate_hz']:>8.4g} {r['span_s']:>9.1f} {r['gaps']:>5} "
                      f"{r['repeats']:>7} {r['reordered']:>9} {r['invalid_beams']:>13}  {', '.join(r['bags'])}"
                      for k, r in rows.items()]
    return "\n".join(lines)


def import_bags(opts: Options) -> tuple[int, dict[str, dict[str, Any]]]:
    """Read the bags, write their mission (the warnings printed as found); returns the mission's
    number and the summary."""
    streams = read_streams(opts.bags, opts.topics, opts.fields, opts.problems)
    streams["dvl"], dropped = joined_json(streams["dvl"], streams.get("dvl_json"), opts.dvl_stamp)
    traj, start, carried = mission(streams, opts)
    T, source, warnings = beam_geometry(traj, carried, opts)
    if dropped:
        warnings.append(f"--dvl-stamp validity: {dropped} ping(s) without a joined JSON report's time_of_validity dropped")
    for w in warnings:  # before the vehicle file may refuse the mission
        print(f"warning: {w}", file=sys.stderr)
    rows = summary(streams)
    vehicle = logfolder.Vehicle(beam_unit_vectors=T, beam_geometry=source, lever_arm_m=opts.lever_arm,
                                mounting_deg=opts.mounting)
    logfolder.write_vehicle(opts.out, vehicle)
    rates = {k: rate(streams[k].stamps) for k in ("imu", "dvl") if k in streams}
    origin = None if opts.origin is None else dict(zip(("lat_deg", "lon_deg", "alt_m"), opts.origin))
    number = logfolder.write_mission(opts.out, opts.mission, traj, start, ", ".join(str(b.resolve()) for b in opts.bags),
                                     rows, rates=rates, origin=origin)
    return number, rows


def main(args: list[str]) -> int:
    """``dvlprob import-log BAG [BAG ...] --out DIR --mission NAME --topic dvl=/b [--topic imu=/a ...]``:
    exit 2 listing every problem at once."""
    try:
        opts = parse(args)
        number, rows = import_bags(opts)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(summary_table(rows))
    navigable = "" if "imu" in rows else " (no IMU: a mission to check with check-data, not to navigate)"
    print(f"mission {opts.mission} (number {number}) written to {opts.out}{navigable}")
    return 0
