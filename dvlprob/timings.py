"""Where a job's time goes: seconds per named phase (metrics.json's ``timings``, the log).

``Timings.active()`` makes a Timings the one that ``phase(name)`` adds to, anywhere below it in
the call stack; without one, ``phase`` times nothing. Phases are exclusive: an inner phase's time
is its own, not its outer phase's, unless the outer one ``absorbs`` (the oracle's and the floor's
own filters count as ``oracle`` and ``floor``, the labels' smoother as ``labels``).
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Iterator

#: The phases of a job, in the order a run meets them (metrics.json lists them so).
PHASES = ("load", "calibrate", "labels", "train", "predict", "filter", "smoother", "ins", "oracle", "floor", "outputs")


class Timings:
    """Seconds per phase, and the open phases (innermost last) with when each last resumed."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.stack: list[tuple[str, bool]] = []
        self.since = 0.0

    @contextmanager
    def active(self) -> Iterator["Timings"]:
        token = CURRENT.set(self)
        try:
            yield self
        finally:
            CURRENT.reset(token)

    def _stop(self, now: float) -> None:
        if self.stack:
            name = self.stack[-1][0]
            self.seconds[name] = self.seconds.get(name, 0.0) + now - self.since
        self.since = now

    @contextmanager
    def phase(self, name: str, absorb: bool = False) -> Iterator[None]:
        if self.stack and self.stack[-1][1]:  # inside an absorbing phase: its time
            yield
            return
        self._stop(time.perf_counter())
        self.stack.append((name, absorb))
        try:
            yield
        finally:
            self._stop(time.perf_counter())
            self.stack.pop()

    def as_json(self) -> dict[str, float]:
        """Seconds per phase in ``PHASES`` order (then any other), rounded to ms."""
        order = [p for p in PHASES if p in self.seconds] + [p for p in self.seconds if p not in PHASES]
        return {p: round(self.seconds[p], 3) for p in order}

    def line(self) -> str:
        return ", ".join(f"{p} {s:.1f}" for p, s in self.as_json().items())


CURRENT: ContextVar[Timings | None] = ContextVar("timings", default=None)


@contextmanager
def phase(name: str, absorb: bool = False) -> Iterator[None]:
    """Time the block as ``name`` in the active Timings (none: untimed)."""
    timings = CURRENT.get()
    if timings is None:
        yield
        return
    with timings.phase(name, absorb):
        yield
