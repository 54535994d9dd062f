"""Every sample checked at the navigator's door, apart from fusion (as PX4's EKF2 checks each
sensor's samples where they enter its buffers): a stamp or value that is not finite, an IMU
sample beyond its sensor's full scale, a DVL velocity beyond the DVL's range, a stamp that
repeats the one before it on its stream, a DVL model whose z is not finite where it would be
used. What fails is dropped, counted by kind and logged once per kind with its first stamp; the
navigator (``dvlprob.nav.navigator``) takes what passes. The batch run pushes its arrays through
the same navigator, so batch and stream share these checks.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dvlprob.core import ACCEL_RANGE_G, DVL_RANGE_MPS, GYRO_RANGE_DPS
from dvlprob.nav.ekf import Measurement
from dvlprob.units import G0

log = logging.getLogger(__name__)

#: The kinds of sample the door drops (``Counts`` has one field per kind).
KINDS = ("nonfinite", "out_of_range", "repeated")
#: An interval longer than this many of a stream's nominal ones is a gap: for the IMU, bridged
#: (``Navigator._bridge``) instead of integrated with the rate of the sample after it; 50 ms at
#: 100 Hz, a few dropped samples, over which one sample's rate is still the motion's (a 16 deg/s
#: turn moves 0.8 deg).
GAP_INTERVALS = 5.0
#: Intervals from which a stream's nominal interval is taken (their median), at its start.
NOMINAL_INTERVALS = 100


@dataclass
class Cadence:
    """A stream's nominal interval, the median of its first ``NOMINAL_INTERVALS`` (None before
    the first), and its gaps: intervals over ``GAP_INTERVALS`` of it."""

    last: float = -np.inf
    intervals: list[float] = field(default_factory=list)
    dt: float | None = None

    def gaps(self, t: np.ndarray) -> list[int]:
        """The indices of the stamps t (K,), finite and in order, that end a gap; t becomes the
        stream's. The stream's first stamp ends none. (The interval from the stream's last stamp
        is a float, the rest an array only for a block: one sample, as a vehicle pushes it, costs
        no array operation.)"""
        first = float(t[0]) - self.last  # inf at the stream's start
        rest = t[1:] - t[:-1] if len(t) > 1 else None
        if len(self.intervals) < NOMINAL_INTERVALS:
            self.intervals += ([first] if np.isfinite(first) else []) + ([] if rest is None else rest.tolist())
            del self.intervals[NOMINAL_INTERVALS:]
            self.dt = float(np.median(self.intervals)) if self.intervals else None
        self.last = float(t[-1])
        if self.dt is None:
            return []
        bound = GAP_INTERVALS * self.dt
        return ([0] if np.isfinite(first) and first > bound else []) + \
            ([] if rest is None else (np.flatnonzero(rest > bound) + 1).tolist())


@dataclass(frozen=True)
class SampleLimits:
    """What a sample may be: the accelerometer's and gyro's full scale [m/s^2], [rad/s] (the
    ``imu`` group; beyond it a sensor clips, so a sample there is not a measurement) and the DVL's
    velocity range [m/s] (``dvl.max_speed_mps``)."""

    accel_range_mps2: float = ACCEL_RANGE_G * G0
    gyro_range_rps: float = float(np.deg2rad(GYRO_RANGE_DPS))
    dvl_range_mps: float = DVL_RANGE_MPS


@dataclass
class SampleChecks:
    """The door of one navigator: ``limits`` applied, what was dropped counted by kind in
    ``counts`` (an object with one int attribute per kind of ``KINDS``, the navigator's
    ``Counts``), the last stamp of each stream (a repeat of it is dropped)."""

    counts: Any
    limits: SampleLimits = field(default_factory=SampleLimits)

    def __post_init__(self) -> None:
        self.last: dict[str, float] = {}

    def drop(self, kind: str, stream: str, t: float, n: int = 1, why: str = "") -> None:
        """Count n samples of ``stream`` dropped for ``kind``; the first of a kind is logged."""
        if not getattr(self.counts, kind):
            log.warning("navigator: %s sample at t = %s s dropped (%s%s); further %s samples are counted, not logged",
                        stream, f"{t:.3f}" if np.isfinite(t) else t, kind, f": {why}" if why else "", kind)
        setattr(self.counts, kind, getattr(self.counts, kind) + n)

    def imu(self, t: np.ndarray, acc: np.ndarray, gyro: np.ndarray) -> np.ndarray:
        """Which IMU samples at stamps t (K,) with acc, gyro (K, 3) pass: finite, inside the full
        scale, and not at the stamp of the sample before (K,) bool. One test covers the first
        two (a NaN is inside no range); why a sample failed is worked out only when one did."""
        keep = np.isfinite(t) & (np.abs(acc).max(1) <= self.limits.accel_range_mps2) & \
            (np.abs(gyro).max(1) <= self.limits.gyro_range_rps)
        kept = slice(None)
        if not keep.all():
            finite = np.isfinite(t) & np.isfinite(acc).all(1) & np.isfinite(gyro).all(1)
            self.drop_all("nonfinite", "IMU", t, ~finite)
            self.drop_all("out_of_range", "IMU", t, finite & ~keep, "beyond the full scale")
            kept = np.flatnonzero(keep)
        stamps = t[kept]
        if len(stamps):
            repeat = stamps[1:] == stamps[:-1] if len(stamps) > 1 else np.zeros(0, dtype=bool)
            repeat = np.concatenate([[float(stamps[0]) == self.last.get("imu")], repeat])
            if repeat.any():
                index = np.arange(len(t))[kept][repeat]
                keep[index] = False
                self.drop("repeated", "IMU", float(t[index[0]]), len(index))
            self.last["imu"] = float(stamps[-1])
        return keep

    def drop_all(self, kind: str, stream: str, t: np.ndarray, bad: np.ndarray, why: str = "") -> None:
        """``drop`` the samples of ``stream`` at stamps t (K,) where ``bad`` (K,) holds, if any."""
        if bad.any():
            self.drop(kind, stream, float(t[np.flatnonzero(bad)[0]]), int(bad.sum()), why)

    def stamp(self, stream: str, t: float) -> bool:
        """Whether a sample of ``stream`` stamped t passes: finite and not the last one's stamp."""
        if not np.isfinite(t):
            self.drop("nonfinite", stream, t, why="its stamp")
            return False
        if self.last.get(stream) == t:
            self.drop("repeated", stream, t)
            return False
        self.last[stream] = t
        return True

    def dvl(self, t: float, beams: np.ndarray | None, velocity: np.ndarray | None
            ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """A DVL sample's beams (4,) and velocity (3,) with what lies beyond the DVL's range marked
        not received (NaN, as a DVL's own invalid flag), counted ``out_of_range``."""
        out = []
        for what, x in (("beam", beams), ("velocity", velocity)):
            if x is not None:
                x = np.array(x, dtype=float)
                bad = np.abs(x) > self.limits.dvl_range_mps  # NaN (not received) is not beyond it
                if bad.any():
                    self.drop("out_of_range", "DVL", t, why=f"a {what} beyond {self.limits.dvl_range_mps:g} m/s")
                    x[bad if what == "beam" else slice(None)] = np.nan
            out.append(x)
        return out[0], out[1]

    def measurement(self, stream: str, t: float, m: Measurement, aid: bool = False) -> bool:
        """Whether a prepared measurement model passes: a usable one has a finite z (a DVL model
        that is not usable, a ping without beams, is the filter's to count) and a DVL's inside
        its range; an aid must be usable."""
        if (m.usable() and not np.isfinite(m.z).all()) or (aid and not m.usable()):
            self.drop("nonfinite", stream, t, why="its value")
            return False
        if not aid and m.usable() and np.abs(m.z).max(initial=0.0) > self.limits.dvl_range_mps:
            self.drop("out_of_range", stream, t, why=f"beyond {self.limits.dvl_range_mps:g} m/s")
            return False
        return True
