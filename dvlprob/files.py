"""Files that many processes share: atomic writes, exclusive locks and content hashes.

Parallel sweep jobs (separate processes, maybe on separate hosts of a cluster) write into one
cache folder; what makes that safe is here, once: a file is written to a private temporary
name and renamed into place (a reader never sees half a file), an ``flock`` serialises the
writers of one thing (released when the holder closes it, or dies), and a result is named by
a hash of what made it: its config (``digest``), its data files' contents (``content_digest``) or
the arrays in memory it was computed from (``array_digest``).
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np

#: Hex digits of a config key (``digest``): 64 bits, no collision among any sweep's configs.
KEY_LENGTH = 16


@contextmanager
def atomic_write(path: Path, suffix: str = "") -> Iterator[Path]:
    """A temporary file of this process beside ``path`` (ending in ``suffix``, for writers that
    append one, like ``np.savez``), renamed onto ``path`` once the block has written it: a
    reader never sees half a file, and a killed writer leaves only the temporary one."""
    tmp = path.with_suffix(f".{os.getpid()}.tmp{suffix}")
    yield tmp
    tmp.replace(path)


@contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """An exclusive ``flock`` on ``path`` (made with its folder if missing) for the block; it is
    released when the file closes, also when the process dies."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def digest(tree: Any, length: int = KEY_LENGTH) -> str:
    """The SHA-1 of a JSON tree (keys sorted; values JSON cannot hold by their ``str``), its first
    ``length`` hex digits: the key of a config, a model or a simulated mission set."""
    return hashlib.sha1(json.dumps(tree, sort_keys=True, default=str).encode()).hexdigest()[:length]


def array_digest(arrays: list[np.ndarray], length: int = KEY_LENGTH) -> str:
    """The SHA-1 of arrays' shapes and float64 bytes, in the order given, its first ``length`` hex
    digits: the key of a result made from data in memory."""
    sha = hashlib.sha1()
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        sha.update(str(a.shape).encode())
        sha.update(a.tobytes())
    return sha.hexdigest()[:length]


#: Bytes read at a time when hashing a file's content.
CHUNK_BYTES = 1 << 20


def content_digest(paths: list[Path], stat_cache: Path | None = None, length: int = KEY_LENGTH) -> str:
    """A digest of the files' contents, in the order given: what a result made from them is keyed
    by, so that an edit in place is seen and a copy elsewhere is the same data. With ``stat_cache``
    (a JSON file ``{path: [size, mtime_ns, sha1]}``, shared by every job of a cache) a file whose
    size and modification time are unchanged is not read again; one that changed is hashed anew
    (so touching a file leaves its digest as it was)."""
    known: dict[str, list] = {}
    if stat_cache is not None and stat_cache.is_file():
        try:
            known = json.loads(stat_cache.read_text())
        except json.JSONDecodeError:  # a file of an older layout: hash everything again
            known = {}
    shas, changed = [], False
    for path in paths:
        name, st = str(Path(path).resolve()), Path(path).stat()
        entry = known.get(name)
        if entry is None or entry[:2] != [st.st_size, st.st_mtime_ns]:
            sha = hashlib.sha1()
            with open(path, "rb") as f:
                for chunk in iter(lambda: f.read(CHUNK_BYTES), b""):
                    sha.update(chunk)
            entry, changed = [st.st_size, st.st_mtime_ns, sha.hexdigest()], True
            known[name] = entry
        shas.append(entry[2])
    if changed and stat_cache is not None:
        with file_lock(stat_cache.with_suffix(".lock")):
            current = json.loads(stat_cache.read_text()) if stat_cache.is_file() else {}
            with atomic_write(stat_cache) as tmp:
                tmp.write_text(json.dumps({**current, **known}))
    return digest(shas, length)
