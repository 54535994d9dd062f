"""The raw messages of an MCAP file, per channel, in the order they were recorded: the MCAP format
(mcap.dev/spec) walked with ``struct.unpack_from`` on a memory map, its chunks decompressed by
rosbags' own ``decompress``. rosbags' reader yields one message at a time through a merge of its
chunks in time order; here a record costs a few slices, which makes a long bag's import a matter
of its file's size (``benchmarks/import_log.py``). rosbags still gives the topics, the types and the
deserialisers; only the message bytes come from here.
"""

from __future__ import annotations

import mmap
import struct
from pathlib import Path

from rosbags.rosbag2.storage_mcap import decompress

from dvlprob.core import DataError

MAGIC = b"\x89MCAP0\r\n"
#: Record opcodes (mcap.dev/spec): channel, message, chunk, data end.
CHANNEL, MESSAGE, CHUNK, DATA_END = 0x04, 0x05, 0x06, 0x0F
#: A record's opcode (1 byte) and length (uint64); a message's channel id, sequence, log and publish time.
RECORD = struct.Struct("<BQ")
MESSAGE_HEAD = struct.Struct("<HIQQ")
#: A chunk's start and end time, uncompressed size and CRC, before its compression's name.
CHUNK_HEAD = struct.Struct("<QQQI")
U16, U32, U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")


def files(bag: Path) -> list[Path]:
    """The MCAP files of a ROS 2 bag folder (its storage is MCAP), else none."""
    return sorted(bag.glob("*.mcap")) if bag.is_dir() else []


def walk(buf: memoryview, topics: set[str], channels: dict[int, str], out: dict[str, list], path: Path,
         times: dict[str, list[int]]) -> None:
    """Append each message of ``topics`` in the records of ``buf`` to ``out[topic]``, and its log
    time [ns] to ``times[topic]``; channels as found."""
    pos, end = 0, len(buf)
    while pos < end:
        if pos + RECORD.size > end:
            raise DataError(f"{path}: truncated (a record header at byte {pos} runs past the end)")
        op, length = RECORD.unpack_from(buf, pos)
        body = pos + RECORD.size
        if body + length > end:
            raise DataError(f"{path}: truncated (a record of {length} bytes at byte {pos} runs past the end)")
        if op == MESSAGE:
            topic = channels.get(U16.unpack_from(buf, body)[0])
            if topic in topics:
                out[topic].append(buf[body + MESSAGE_HEAD.size: body + length])
                times[topic].append(MESSAGE_HEAD.unpack_from(buf, body)[2])
        elif op == CHANNEL:
            channel = U16.unpack_from(buf, body)[0]
            size = U32.unpack_from(buf, body + 4)[0]
            channels[channel] = bytes(buf[body + 8: body + 8 + size]).decode()
        elif op == CHUNK:
            _, _, size, crc = CHUNK_HEAD.unpack_from(buf, body)
            at = body + CHUNK_HEAD.size
            name_size = U32.unpack_from(buf, at)[0]
            compression = bytes(buf[at + 4: at + 4 + name_size]).decode()
            at += 4 + name_size
            records = U64.unpack_from(buf, at)[0]
            data = buf[at + 8: at + 8 + records]
            raw = data if not compression else memoryview(decompress(bytes(data), compression, size, crc))
            walk(raw, topics, channels, out, path, times)
        elif op == DATA_END:
            return
        pos = body + length


def raw_messages(bag: Path, topics: set[str], times: dict[str, list[int]] | None = None) -> dict[str, list[memoryview]]:
    """Each topic's raw messages (CDR) in the MCAP files of ``bag``, in recording order, and their
    log times [ns] into ``times`` where given; a DataError naming the file for one that is not
    MCAP or is truncated."""
    out: dict[str, list[memoryview]] = {t: [] for t in topics}
    times = {t: [] for t in topics} if times is None else times
    for t in topics:
        times.setdefault(t, [])
    for path in files(bag):
        with open(path, "rb") as f:
            buf = memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))
        if bytes(buf[: len(MAGIC)]) != MAGIC:
            raise DataError(f"{path}: not an MCAP file (no magic)")
        walk(buf[len(MAGIC):], topics, {}, out, path, times)
    return out
