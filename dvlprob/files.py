"""Files that many processes share: atomic writes, exclusive locks and content hashes.

Parallel sweep jobs (separate processes, maybe on separate hosts of a cluster) write into one
cache folder; what makes that safe is here, once: a file is written to a private temporary
name and renamed into place (a reader never sees half a file), an ``flock`` serialises the
writers of one thing (released when the holder closes it, or dies), and a result is named by
a hash of what made it.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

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
