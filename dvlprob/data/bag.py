"""The streams of one mission's ROS bags (``dvlprob import-log``, ``dvlprob.data.importlog``): ROS 1
``.bag`` files and ROS 2 folders with sqlite3 or MCAP storage, read with ``rosbags`` and the
message types of each bag's own embedded definitions (a vendor type with no installed package
decodes too). A mission may come in several bags (``rosbag record --split``, or the IMU and the
DVL logged by two processes): each topic is read from every bag that has it, and the pieces are
merged in stamp order, less the messages two recordings share.

Times are header stamps as int64 ns since the epoch (a ``std_msgs/String`` has none: the record
time); each stream is sorted by stamp (messages recorded slightly out of order), exact repeats are
dropped and counted, and a stamp that jumps back by more than ``REORDER_WINDOW_S`` within one bag
is a driver's clock reset: an error. The DVL is decoded by its fields (``dvlprob.data.dvlmsg``),
the Water Linked JSON reports by ``dvlprob.data.wljson``.

The IMU stream, millions of messages in a long log, is decoded as arrays
(``rosmsg.decode_imu_block``): each run of messages of one length is one ``np.frombuffer``, its
first message checked against rosbags' own deserialisation, and a run that disagrees is
deserialised message by message. Every other stream is deserialised message by message.
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from dvlprob.data import dvlmsg, mcap, wljson
from dvlprob.core import DataError
from dvlprob.data.rosmsg import (NS, TYPES, block_agrees, decode_imu_block, decode_message, imu_values, normalise_type,
                                 stacked, stamp_ns)

#: Every stream a mission may have: the IMU, the DVL (by its fields, any type), the Water Linked
#: JSON reports, GT, depth and position fixes.
KINDS = ("imu", "dvl", "dvl_json", "gt", "depth", "fix")
#: The Water Linked drivers' JSON topic's type.
STRING = "std_msgs/msg/String"
#: A stamp this far behind the latest one of its stream is a clock reset, not a message recorded
#: out of order [s]: bag recorders interleave messages by arrival, within transport latencies far
#: below a second.
REORDER_WINDOW_S = 1.0


@dataclass
class Stream:
    """One topic's messages in stamp order: stamps (K,) int64 ns, the decoded values, their record
    times (K,) [ns], and what was found on the way (for the summary): the bags it came from, the
    DVL's family."""

    kind: str
    topic: str
    msgtype: str
    stamps: np.ndarray
    values: dict[str, np.ndarray]
    record: np.ndarray
    repeats: int = 0
    reordered: int = 0
    bags: list[str] = field(default_factory=list)
    family: str = ""
    #: The frames its first message names: its header's ``frame_id`` and, for an odometry, its
    #: ``child_frame_id`` ("" where it has none).
    frame_id: str = ""
    child_frame_id: str = ""


def open_bag(bag: Path) -> Any:
    """An open rosbags reader of ``bag``; a DataError for one that cannot be read."""
    from rosbags.highlevel import AnyReader

    if not bag.exists():
        raise DataError(f"{bag}: not found")
    try:
        reader = AnyReader([bag])
        reader.open()
    except Exception as e:  # rosbags' errors for a truncated, empty or foreign file
        raise DataError(f"{bag}: cannot read the bag (truncated or not a ROS bag?): {e}") from e
    return reader


def first_message(reader: Any, topic: str) -> Any:
    connections = [c for c in reader.connections if c.topic == topic]
    for connection, _, data in reader.messages(connections=connections):
        return reader.deserialize(bytes(data), connection.msgtype)
    return None


def check_topics(readers: dict[Path, Any], topics: dict[str, str], fields: dict[str, str]) -> tuple[list[str], dvlmsg.Family | None]:
    """Every problem with ``topics`` in the bags at once (a topic in none of them, with theirs
    listed; a type not of its kind; a DVL that matches no family or a ``--field`` that does not
    resolve), and the DVL's family."""
    problems, family = [], None
    available = {b: {c.topic: normalise_type(c.msgtype) for c in r.connections} for b, r in readers.items()}
    for kind, topic in topics.items():
        holders = [b for b, a in available.items() if topic in a]
        if not holders:
            listed = "; ".join(f"{t} ({m})" for t, m in sorted({t: m for a in available.values() for t, m in a.items()}.items()))
            problems.append(f"--topic {kind}={topic}: not in {', '.join(map(str, readers))} (its topics: {listed or 'none'})")
            continue
        msgtype = available[holders[0]][topic]
        accepted = (STRING,) if kind == "dvl_json" else TYPES.get(kind)
        if accepted is not None and msgtype not in accepted:
            problems.append(f"--topic {kind}={topic}: type {msgtype} is not one dvlprob reads as {kind} (accepted: "
                            f"{', '.join(accepted)})")
        elif kind == "dvl":
            msg = first_message(readers[holders[0]], topic)
            if msg is None:
                problems.append(f"--topic dvl={topic}: no messages in the bag")
                continue
            try:
                family = dvlmsg.match(msg, msgtype, topic, fields)
            except DataError as e:
                problems.append(str(e))
    return problems, family


def read_streams(bags: list[Path], topics: dict[str, str], fields: dict[str, str] | None = None,
                 problems: list[str] | None = None) -> dict[str, Stream]:
    """Each kind's topic read from every bag that has it, decoded, merged, sorted and de-duplicated;
    one DataError listing every problem (``problems`` already found, then ``check_topics``'), a
    clock reset, or a bag that cannot be read (truncated)."""
    problems = list(problems or [])
    readers: dict[Path, Any] = {}
    for bag in bags:
        try:
            readers[bag] = open_bag(bag)
        except DataError as e:
            problems.append(str(e))
    try:
        found, family = check_topics(readers, topics, fields or {}) if readers else ([], None)
        if problems + found:
            raise DataError("\n".join(problems + found))
        pieces: dict[str, list[Stream]] = {kind: [] for kind in topics}
        for bag, reader in readers.items():
            kinds = {topic: kind for kind, topic in topics.items() if topic in {c.topic for c in reader.connections}}
            for kind, (raw, record) in raw_messages(bag, reader, kinds).items():
                msgtype = normalise_type(next(c.msgtype for c in reader.connections if c.topic == topics[kind]))
                if raw:
                    pieces[kind].append(decode_stream(reader, kind, topics[kind], msgtype, raw, record, family, bag))
        streams = {kind: merge(p) for kind, p in pieces.items() if p}
        empty = [kind for kind in topics if kind not in streams]
        if empty:
            raise DataError("; ".join(f"--topic {k}={topics[k]}: no messages in the bag" for k in empty))
        return streams
    finally:
        for reader in readers.values():
            reader.close()


def raw_messages(bag: Path, reader: Any, kinds: dict[str, str]) -> dict[str, tuple[list[bytes], np.ndarray]]:
    """The raw messages and record times [ns] of the topics ``kinds`` (topic -> kind) of one bag."""
    raw: dict[str, list] = {kind: [] for kind in kinds.values()}
    times: dict[str, list[int]] = {kind: [] for kind in kinds.values()}
    connections = [c for c in reader.connections if c.topic in kinds]
    source = reader.readers[0] if len(reader.readers) == 1 else reader  # without AnyReader's merge
    try:
        if mcap.files(bag):  # MCAP storage: its records walked directly (dvlprob.data.mcap)
            log_times: dict[str, list[int]] = {}
            for topic, messages in mcap.raw_messages(bag, set(kinds), log_times).items():
                raw[kinds[topic]], times[kinds[topic]] = messages, log_times[topic]
        else:
            for connection, stamp, data in source.messages(connections=connections):
                raw[kinds[connection.topic]].append(data)
                times[kinds[connection.topic]].append(stamp)
    except (sqlite3.DatabaseError, EOFError) as e:
        raise DataError(f"{bag}: truncated or corrupt ({e})") from e
    except Exception as e:
        if type(e).__module__.startswith("rosbags"):
            raise DataError(f"{bag}: truncated or corrupt ({e})") from e
        raise
    return {kind: (raw[kind], np.asarray(times[kind], dtype=np.int64)) for kind in raw}


def decode_stream(reader: Any, kind: str, topic: str, msgtype: str, raw: list[bytes], record: np.ndarray,
                  family: dvlmsg.Family | None, bag: Path) -> Stream:
    """One topic's raw messages of one bag decoded (the IMU as arrays, ``decode_imu_block``; the DVL
    by its ``family``; the JSON reports stamped by their record times), in stamp order."""
    deserialise: Callable[[bytes], Any] = lambda data: reader.deserialize(bytes(data), msgtype)  # noqa: E731
    if kind == "imu":
        stamps, values = [], []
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
    elif kind == "dvl_json":
        reports = [(r, wljson.parse(deserialise(m).data)) for r, m in zip(record, raw)]
        kept = [(r, p) for r, p in reports if p is not None]
        if not kept:
            raise DataError(f"--topic dvl_json={topic}: no Water Linked velocity report in {bag}")
        t = np.array([r for r, _ in kept], dtype=np.int64)
        v = stacked([p for _, p in kept])
        raw, record = [raw[i] for i, (_, p) in enumerate(reports) if p is not None], t
    else:
        messages = [deserialise(r) for r in raw]
        t = np.array([stamp_ns(m) for m in messages], dtype=np.int64)
        decoded = [dvlmsg.decode(family, m) for m in messages] if kind == "dvl" else \
            [decode_message(kind, msgtype, m) for m in messages]
        v = stacked(decoded)
    first = deserialise(raw[0])
    header = getattr(first, "header", None)
    return ordered(Stream(kind, topic, msgtype, t, v, record, bags=[str(bag)],
                          family=family.name if kind == "dvl" and family else "",
                          frame_id=str(getattr(header, "frame_id", "")),
                          child_frame_id=str(getattr(first, "child_frame_id", ""))), raw)


def ordered(stream: Stream, raw: list[bytes]) -> Stream:
    """The stream in stamp order less exact repeats (the same stamp and bytes), after the clock check."""
    t, kind, topic = stream.stamps, stream.kind, stream.topic
    latest = np.maximum.accumulate(t)
    back = np.flatnonzero(t < latest - int(REORDER_WINDOW_S * NS))
    if back.size:
        i = back[0]
        raise DataError(f"--topic {kind}={topic}: the clock jumps back by {(latest[i] - t[i]) / NS:.3f} s at message "
                        f"{i} (stamp {t[i]} ns after {latest[i]} ns) in {stream.bags[0]}: a driver's clock reset; split "
                        "the bag there")
    order = np.argsort(t, kind="stable")
    ts = t[order]
    repeat = np.concatenate([[False], ts[1:] == ts[:-1]])
    for i in np.flatnonzero(repeat):
        repeat[i] = raw[order[i]] == raw[order[i - 1]]
    keep = order[~repeat]
    return replace(stream, stamps=ts[~repeat], values={k: v[keep] for k, v in stream.values.items()},
                   record=stream.record[keep], repeats=int(repeat.sum()), reordered=int(np.count_nonzero(t < latest)))


def merge(pieces: list[Stream]) -> Stream:
    """One topic's streams from several bags as one: in stamp order, less the messages that two
    recordings both hold (the same stamp and values), counted as repeats."""
    if len(pieces) == 1:
        return pieces[0]
    t = np.concatenate([p.stamps for p in pieces])
    values = {k: np.concatenate([p.values[k] for p in pieces]) for k in pieces[0].values}
    record = np.concatenate([p.record for p in pieces])
    order = np.argsort(t, kind="stable")
    t = t[order]
    flat = np.column_stack([values[k][order].reshape(len(t), -1) for k in values])
    same = np.concatenate([[False], (t[1:] == t[:-1]) & np.all((flat[1:] == flat[:-1]) | (np.isnan(flat[1:]) & np.isnan(flat[:-1])), 1)])
    keep = order[~same]
    return replace(pieces[0], stamps=t[~same], values={k: v[keep] for k, v in values.items()}, record=record[keep],
                   repeats=sum(p.repeats for p in pieces) + int(same.sum()), reordered=sum(p.reordered for p in pieces),
                   bags=[b for p in pieces for b in p.bags])
