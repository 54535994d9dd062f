"""Results a process remembers by what they were computed from: the jobs of a sweep that share a
process (Hydra's basic launcher, a joblib worker) show every estimator beside the same
yardsticks (the floor, the oracle at one bias level, pure INS, the smoother's labels), whose
filter and INS runs are then made once. A result is kept under the SHA-1 of its pickled inputs
and handed out as a copy, so that a caller's change never reaches the next caller."""

from __future__ import annotations

import copy
import hashlib
import pickle
from collections import OrderedDict
from typing import Any, Callable, TypeVar

import numpy as np

T = TypeVar("T")

#: Pickle protocol of ``key``: protocol 4 writes an array's values in order whatever its memory
#: layout, where protocol 5 pickles a strided view and a copy of it to different bytes.
KEY_PROTOCOL = 4


def key(*inputs: object) -> str:
    """The SHA-1 of the pickled inputs: equal keys, equal inputs."""
    return hashlib.sha1(pickle.dumps(inputs, protocol=KEY_PROTOCOL)).hexdigest()


def array_bytes(tree: Any) -> int:
    """The bytes of the arrays in a result: in its tuples and lists and the fields of its objects."""
    if isinstance(tree, np.ndarray):
        return tree.nbytes
    if isinstance(tree, (tuple, list)):
        return sum(map(array_bytes, tree))
    return sum(map(array_bytes, vars(tree).values())) if hasattr(tree, "__dict__") else 0


class Remembered:
    """The results of one function, up to ``max_bytes`` of their arrays, the least recently used
    dropped first (the newest is always kept)."""

    def __init__(self, max_bytes: int):
        self.max_bytes = max_bytes
        self.results: OrderedDict[str, tuple[Any, int]] = OrderedDict()

    def get(self, inputs: tuple, compute: Callable[[], T]) -> T:
        """A copy of what ``compute()`` returns, computed only if ``inputs`` (all that it reads)
        have no result yet."""
        k = key(*inputs)
        if k not in self.results:
            result = compute()
            self.results[k] = result, array_bytes(result)
            while len(self.results) > 1 and sum(size for _, size in self.results.values()) > self.max_bytes:
                self.results.popitem(last=False)
        self.results.move_to_end(k)
        return copy.deepcopy(self.results[k][0])
