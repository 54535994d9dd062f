"""One ROS bag as one mission of a log folder (``dvlprob import-log``): ROS 1 ``.bag``, or a ROS 2
folder with sqlite3 or MCAP storage, read with ``rosbags`` and the message types of the bag's own
embedded definitions (a vendor type with no installed package decodes too).

Frames follow REP-103/105: body FLU, world ENU, unless ``--frame KIND=frd`` / ``--world
KIND=ned`` names another convention for a stream. Everything is turned exactly into the project's
FRD body and NED navigation frames (a 180 deg turn about x for the body, the swap of x and y and
the flip of z for the world), and ENU positions from the ``--origin`` into WGS-84 geodetic ones
with pymap3d. Times are header stamps as int64 ns since the epoch; each stream is sorted by stamp
(messages recorded slightly out of order), exact repeats are dropped and counted, and a stamp
that jumps back by more than ``REORDER_WINDOW_S`` is a driver's clock reset: an error.

The IMU stream, millions of messages in a long log, is decoded as arrays
(``rosmsg.decode_imu_block``): each run of messages of one length is one ``np.frombuffer``, its
first message checked against rosbags' own deserialisation, and a run that disagrees is
deserialised message by message. Every other stream is deserialised message by message.
"""

from __future__ import annotations

import argparse
import logging
import sqlite3
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from dvlprob.data import mcap
from dvlprob.data.akit import GAP_FACTOR, DataError
from dvlprob.data.logfolder import Vehicle, write_mission, write_vehicle
from dvlprob.data.rosmsg import (NS, TYPES, Frames, block_agrees, decode_imu_block, decode_message, imu_values,
                                 normalise_type, stacked, stamp_ns)
from dvlprob.data.trajectory import Depth, DVLData, GroundTruth, IMUData, PositionFixes, Trajectory
from dvlprob.dvl import N_BEAMS
from dvlprob.rotations import euler_to_dcm

log = logging.getLogger(__name__)

#: Exit status for bad input (as the app's).
EXIT_BAD_INPUT = 2
#: A stamp this far behind the latest one of its stream is a clock reset, not a message recorded
#: out of order [s]: bag recorders interleave messages by arrival, within transport latencies far
#: below a second.
REORDER_WINDOW_S = 1.0
#: Seawater density [kg/m^3] and the standard atmosphere [Pa] (defaults of --water-density,
#: --air-pressure), standard gravity [m/s^2] (CGPM 1901): depth = (p - p_air) / (rho g).
SEAWATER_DENSITY, STANDARD_ATMOSPHERE_PA, STANDARD_GRAVITY = 1025.0, 101325.0, 9.80665


@dataclass
class Stream:
    """One topic's messages in stamp order: stamps (K,) int64 ns and the decoded values, and what
    was found on the way (for the summary)."""

    kind: str
    topic: str
    msgtype: str
    stamps: np.ndarray
    values: dict[str, np.ndarray]
    repeats: int = 0
    reordered: int = 0
    invalid_beams: int = 0


def read_streams(bag: Path, topics: dict[str, str]) -> dict[str, Stream]:
    """Each kind's topic read, decoded, sorted and de-duplicated; a DataError for a topic not in
    the bag (listing those that are), a type this reader does not take, a clock reset, or a bag
    that cannot be read (truncated)."""
    from rosbags.highlevel import AnyReader

    try:
        reader = AnyReader([bag])
        reader.open()
    except Exception as e:  # rosbags' errors for a truncated, empty or foreign file
        raise DataError(f"{bag}: cannot read the bag (truncated or not a ROS bag?): {e}") from e
    try:
        available = {c.topic: normalise_type(c.msgtype) for c in reader.connections}
        for kind, topic in topics.items():
            if topic not in available:
                listed = "; ".join(f"{t} ({m})" for t, m in sorted(available.items())) or "none"
                raise DataError(f"--topic {kind}={topic}: not in {bag} (its topics: {listed})")
            if available[topic] not in TYPES[kind]:
                raise DataError(f"--topic {kind}={topic}: type {available[topic]} is not one dvlprob reads as {kind} "
                                f"(accepted: {', '.join(TYPES[kind])})")
        raw: dict[str, list[bytes]] = {kind: [] for kind in topics}
        kind_of = {topic: kind for kind, topic in topics.items()}
        connections = [c for c in reader.connections if c.topic in kind_of]
        # one ROS 2 folder, or one ROS 1 file, is one reader: its own stream, without AnyReader's merge
        source = reader.readers[0] if len(reader.readers) == 1 else reader
        lists = {c.id: raw[kind_of[c.topic]] for c in connections}
        try:
            if mcap.files(bag):  # MCAP storage: its records walked directly (dvlprob.data.mcap)
                for topic, messages in mcap.raw_messages(bag, set(kind_of)).items():
                    raw[kind_of[topic]] = messages
            else:
                for connection, _, data in source.messages(connections=connections):
                    lists[connection.id].append(data)
        except (sqlite3.DatabaseError, EOFError) as e:
            raise DataError(f"{bag}: truncated or corrupt ({e})") from e
        except Exception as e:
            if type(e).__module__.startswith("rosbags"):
                raise DataError(f"{bag}: truncated or corrupt ({e})") from e
            raise
        return {kind: decode_stream(reader, kind, topics[kind], available[topics[kind]], raw[kind]) for kind in topics}
    finally:
        reader.close()


def decode_stream(reader: Any, kind: str, topic: str, msgtype: str, raw: list[bytes]) -> Stream:
    """One topic's raw messages decoded (the IMU as arrays, ``decode_imu_block``), in stamp order."""
    if not raw:
        raise DataError(f"--topic {kind}={topic}: no messages in the bag")
    deserialise: Callable[[bytes], Any] = lambda data: reader.deserialize(bytes(data), msgtype)  # noqa: E731
    stamps, values = [], []
    if kind == "imu":
        lengths = np.fromiter((len(r) for r in raw), dtype=np.int64, count=len(raw))
        bounds = np.flatnonzero(np.diff(lengths)) + 1
        for lo, hi in zip(np.concatenate([[0], bounds]), np.concatenate([bounds, [len(raw)]])):
            block = decode_imu_block(raw[lo:hi], reader.is2)
            if block is not None and block_agrees(block, deserialise(raw[lo])):
                stamps.append(block[0])
                values.append(imu_values(block[1]))
            else:
                messages = [deserialise(r) for r in raw[lo:hi]]
                stamps.append(np.array([stamp_ns(m) for m in messages], dtype=np.int64))
                values.append(stacked([decode_message(kind, msgtype, m) for m in messages]))
        t = np.concatenate(stamps)
        v = {k: np.concatenate([x[k] for x in values]) for k in values[0]}
    else:
        messages = [deserialise(r) for r in raw]
        t = np.array([stamp_ns(m) for m in messages], dtype=np.int64)
        v = stacked([decode_message(kind, msgtype, m) for m in messages])
    return ordered(kind, topic, msgtype, t, v, raw)


def ordered(kind: str, topic: str, msgtype: str, t: np.ndarray, values: dict[str, np.ndarray], raw: list[bytes]) -> Stream:
    """The stream in stamp order less exact repeats (the same stamp and bytes), after the clock check."""
    latest = np.maximum.accumulate(t)
    back = np.flatnonzero(t < latest - int(REORDER_WINDOW_S * NS))
    if back.size:
        i = back[0]
        raise DataError(f"--topic {kind}={topic}: the clock jumps back by {(latest[i] - t[i]) / NS:.3f} s at message "
                        f"{i} (stamp {t[i]} ns after {latest[i]} ns): a driver's clock reset; split the bag there")
    reordered = int(np.count_nonzero(t < latest))
    order = np.argsort(t, kind="stable")
    t = t[order]
    same = np.concatenate([[False], t[1:] == t[:-1]])
    repeat = same.copy()
    for i in np.flatnonzero(same):
        repeat[i] = raw[order[i]] == raw[order[i - 1]]
    keep = order[~repeat]
    stream = Stream(kind, topic, msgtype, t[~repeat], {k: v[keep] for k, v in values.items()},
                    repeats=int(repeat.sum()), reordered=reordered)
    if kind == "dvl":
        stream.invalid_beams = int(np.count_nonzero(~np.isfinite(stream.values["beams"]))) \
            if np.isfinite(stream.values["beams"]).any() else 0
    return stream


@dataclass
class Options:
    """import-log's options beyond the bag (``parse``)."""

    bag: Path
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


def mission(streams: dict[str, Stream], opts: Options) -> tuple[Trajectory, Vehicle, int]:
    """The mission's ``Trajectory`` (times from its first stamp), the vehicle and the start [ns]."""
    start = int(min(s.stamps[0] for s in streams.values()))
    sec = lambda s: (s.stamps - start) / NS  # noqa: E731  int64 difference first: no float64 of 1.7e9 s
    frames = lambda kind: opts.frames.get(kind, Frames())  # noqa: E731
    imu, dvl = streams["imu"], streams["dvl"]
    # REP-145: an orientation covariance of -1 (or a zero quaternion) says the IMU gives no orientation
    has_orientation = bool(np.all(imu.values["q_cov0"] != -1) and np.all(np.linalg.norm(imu.values["q"], axis=1) > 0))
    imu_data = IMUData(t=sec(imu), acc=frames("imu").vector(imu.values["acc"]), gyro=frames("imu").vector(imu.values["gyro"]),
                       euler=frames("imu").attitude(imu.values["q"]) if has_orientation else None)
    units = dvl.values["units"]
    found = np.isfinite(units).all(axis=(1, 2))
    if found.any():
        T = frames("dvl").vector(units[np.flatnonzero(found)[0]])
    elif opts.beam_unit_vectors is not None:
        T = np.asarray(opts.beam_unit_vectors, dtype=float)
    elif np.isfinite(dvl.values["beams"]).any():
        raise DataError(f"--topic dvl={dvl.topic}: {dvl.msgtype} carries beam velocities but not the beams' geometry: give "
                        "--beam-unit-vectors X,Y,Z;X,Y,Z;X,Y,Z;X,Y,Z (FRD, in the message's beam order)")
    else:
        T = None
    beams = dvl.values["beams"] if np.isfinite(dvl.values["beams"]).any() else None
    dvl_data = DVLData(t=sec(dvl), v=frames("dvl").vector(dvl.values["v"]), beams=beams)
    gt = None
    if "gt" in streams:
        g = streams["gt"]
        pos = frames("gt").position(g.values["p"], opts.origin, g.topic)
        euler = frames("gt").attitude(g.values["q"])
        v_ned = np.einsum("kij,kj->ki", euler_to_dcm(euler), frames("gt").vector(g.values["v"]))
        gt = GroundTruth(t=sec(g), lat=pos[:, 0], lon=pos[:, 1], alt=pos[:, 2], v_ned=v_ned, euler=euler)
    depth = None
    if "depth" in streams:
        d = streams["depth"]
        depth = Depth(sec(d), (d.values["pressure"] - opts.air_pressure) / (opts.water_density * STANDARD_GRAVITY))
    fixes = None
    if "fix" in streams:
        f = streams["fix"]
        if "geodetic" in f.values:
            g = f.values["geodetic"]
            pos = np.column_stack([np.deg2rad(g[:, 0]), np.deg2rad(g[:, 1]), g[:, 2]])
        else:
            pos = frames("fix").position(f.values["p"], opts.origin, f.topic)
        fixes = PositionFixes(sec(f), pos[:, 0], pos[:, 1], pos[:, 2], f.values["std"])
    vehicle = Vehicle(beam_unit_vectors=None if T is None else T.tolist(),
                      lever_arm_m=opts.lever_arm, mounting_deg=opts.mounting,
                      imu_rate_hz=rate(imu.stamps), dvl_rate_hz=rate(dvl.stamps),
                      origin=None if opts.origin is None else dict(zip(("lat_deg", "lon_deg", "alt_m"), opts.origin)))
    traj = Trajectory(number=1, imu=imu_data, gt=gt, dvl=dvl_data, depth=depth, fixes=fixes, name=opts.mission)
    return traj, vehicle, start


def rate(stamps: np.ndarray) -> float:
    """A stream's rate [Hz]: one over its median interval, to 6 significant digits."""
    return float(f"{NS / float(np.median(np.diff(stamps))):.6g}") if len(stamps) > 1 else 0.0


def summary(streams: dict[str, Stream]) -> dict[str, dict[str, Any]]:
    """Per stream: count, rate, span, gaps, repeats, reordered messages, invalid beams."""
    out = {}
    for kind, s in streams.items():
        dt = np.diff(s.stamps)  # a gap: an interval longer than GAP_FACTOR median ones (as A-KIT's reader)
        gaps = int(np.count_nonzero(dt > GAP_FACTOR * np.median(dt))) if len(dt) else 0
        out[kind] = {"topic": s.topic, "type": s.msgtype, "count": int(len(s.stamps)), "rate_hz": rate(s.stamps),
                     "span_s": float((s.stamps[-1] - s.stamps[0]) / NS), "gaps": gaps, "repeats": s.repeats,
                     "reordered": s.reordered, "invalid_beams": s.invalid_beams}
    return out


def summary_table(rows: dict[str, dict[str, Any]]) -> str:
    head = f"{'stream':>6} {'topic':>18} {'count':>9} {'rate_hz':>8} {'span_s':>9} {'gaps':>5} {'repeats':>7} " \
           f"{'reordered':>9} {'invalid_beams':>13}"
    lines = [head] + [f"{k:>6} {r['topic']:>18} {r['count']:>9} {r['rate_hz']:>8.4g} {r['span_s']:>9.1f} {r['gaps']:>5} "
                      f"{r['repeats']:>7} {r['reordered']:>9} {r['invalid_beams']:>13}" for k, r in rows.items()]
    return "\n".join(lines)


def floats(text: str, n: int, option: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n:
        raise DataError(f"{option}: expected {n} comma-separated numbers, got {text!r}")
    return values


def parse(args: list[str]) -> Options:
    """import-log's arguments; a DataError naming the option that is wrong."""
    p = argparse.ArgumentParser(prog="dvlprob import-log", description="One ROS bag as one mission of a log folder "
                                "(docs/own_vehicle.md).")
    p.add_argument("bag", type=Path, help="a ROS 1 .bag, or a ROS 2 bag folder (sqlite3 or MCAP)")
    p.add_argument("--out", type=Path, required=True, help="the log folder (made if missing)")
    p.add_argument("--mission", required=True, help="the mission's name in the log folder")
    p.add_argument("--topic", action="append", default=[], metavar="KIND=TOPIC",
                   help=f"a stream's topic; KIND one of {', '.join(TYPES)} (imu and dvl required)")
    p.add_argument("--frame", action="append", default=[], metavar="KIND=flu|frd", help="a stream's body frame (default flu)")
    p.add_argument("--world", action="append", default=[], metavar="KIND=enu|ned", help="a stream's world frame (default enu)")
    p.add_argument("--origin", metavar="LAT_DEG,LON_DEG,ALT_M", help="the geodetic origin of the local ENU frame")
    p.add_argument("--water-density", type=float, default=SEAWATER_DENSITY, help="[kg/m^3], for depth from pressure")
    p.add_argument("--air-pressure", type=float, default=STANDARD_ATMOSPHERE_PA, help="[Pa], for depth from pressure")
    p.add_argument("--lever-arm", default="0,0,0", metavar="X,Y,Z", help="the DVL's position from the IMU, body FRD [m]")
    p.add_argument("--mounting", default="0,0,0", metavar="R,P,Y", help="the DVL frame's roll, pitch, yaw in the body [deg]")
    p.add_argument("--beam-unit-vectors", metavar="X,Y,Z;...", help="the beams' unit vectors (FRD) when the DVL message has none")
    try:
        a = p.parse_args(args)
    except SystemExit as e:
        if e.code == 0:  # --help
            raise
        raise DataError("import-log: bad arguments (see dvlprob import-log --help)") from None
    topics = {}
    for item in a.topic:
        kind, _, topic = item.partition("=")
        if kind not in TYPES or not topic:
            raise DataError(f"--topic {item}: KIND=TOPIC with KIND one of {', '.join(TYPES)}")
        topics[kind] = topic
    missing = [k for k in ("imu", "dvl") if k not in topics]
    if missing:
        raise DataError(f"--topic: {' and '.join(missing)} required (--topic {missing[0]}=/topic)")
    frames: dict[str, Frames] = {}
    for option, values, attr in (("--frame", a.frame, "body"), ("--world", a.world, "world")):
        allowed = ("flu", "frd") if attr == "body" else ("enu", "ned")
        for item in values:
            kind, _, conv = item.partition("=")
            if kind not in TYPES or conv.lower() not in allowed:
                raise DataError(f"{option} {item}: KIND={'|'.join(allowed)} with KIND one of {', '.join(TYPES)}")
            old = frames.get(kind, Frames())
            frames[kind] = Frames(**{"body": old.body, "world": old.world, attr: conv.lower()})
    units = None
    if a.beam_unit_vectors:
        rows = a.beam_unit_vectors.split(";")
        units = [floats(r, 3, "--beam-unit-vectors") for r in rows]
        if len(units) != N_BEAMS:
            raise DataError(f"--beam-unit-vectors: {N_BEAMS} rows X,Y,Z separated by ';', got {len(units)}")
    return Options(a.bag, a.out, a.mission, topics, frames,
                   tuple(floats(a.origin, 3, "--origin")) if a.origin else None, a.water_density, a.air_pressure,
                   floats(a.lever_arm, 3, "--lever-arm"), floats(a.mounting, 3, "--mounting"), units)


def import_bag(opts: Options) -> tuple[int, dict[str, dict[str, Any]]]:
    """Read the bag, write its mission; returns the mission's number and the summary."""
    if not opts.bag.exists():
        raise DataError(f"{opts.bag}: not found")
    streams = read_streams(opts.bag, opts.topics)
    traj, vehicle, start = mission(streams, opts)
    rows = summary(streams)
    write_vehicle(opts.out, vehicle)
    number = write_mission(opts.out, opts.mission, traj, start, f"{opts.bag.resolve()}", rows)
    return number, rows


def main(args: list[str]) -> int:
    """``dvlprob import-log BAG --out DIR --mission NAME --topic imu=/a --topic dvl=/b [...]``:
    exit 2 naming what is wrong."""
    try:
        opts = parse(args)
        number, rows = import_bag(opts)
    except DataError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(summary_table(rows))
    print(f"mission {opts.mission} (number {number}) written to {opts.out}")
    return 0
