"""The navigator a vehicle runs: the INS/DVL filter (``dvlprob.nav.ekf``) fed one sample at a
time, in constant memory, driven by the data's stamps alone (never the wall clock).

Samples come in as they arrive (``push_imu``, ``push_dvl``, ``push_depth``, ``push_fix``; a
prepared measurement model with ``push_measurement`` and ``push_aid``), stamped in seconds on the
mission's clock (the navigator's caller turns a log's nanoseconds into it, ``dvlprob.replay``).
As PX4's EKF2 fuses on a delayed horizon, a sample waits ``max_delay_s`` behind the newest stamp
seen and is then released in stamp order; one older than what was already released is dropped
and counted (``late``), and a stamp more than ``CLOCK_RESET_S`` behind the newest is a clock
reset: the queues are emptied, the state is kept and its time moved to the new clock, with a
warning. At equal stamps the IMU goes first, then the aiding, then the DVL.

A released DVL sample becomes a measurement model (``dvl_model``: the estimator in the loop,
``dvlprob.run.pings``) and waits, in order, until the IMU covers its epoch
(``INSDVLFilter.imu_needed``); then the filter takes one ``step`` and the epoch's ``Epoch`` is
returned. The aiding it updates with is what was released since the DVL sample before it: the
newest depth and every position fix. The IMU is kept only from the filter's time on (about one
DVL interval plus the delay), so memory does not grow with the mission. ``finish`` steps what is
left at the end of a mission, as the batch run does with its whole arrays: ``navigate`` in
``dvlprob.nav.mission`` is this loop, so the two give the same numbers.
"""

from __future__ import annotations

import copy
import heapq
import logging
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

import numpy as np

from dvlprob.data.trajectory import IMUData
from dvlprob.nav.aiding import AidingSensors, DepthMeasurement, PositionFix
from dvlprob.nav.checks import KINDS, Cadence, SampleChecks, SampleLimits
from dvlprob.nav.ekf import INSDVLFilter, Measurement
from dvlprob.nav.results import Epoch
from dvlprob.nav.ins import NavState

log = logging.getLogger(__name__)

#: A stamp this far [s] behind the newest one seen is a clock reset, not a late sample: ten pings
#: of a 1 Hz DVL, beyond any transport delay of a working vehicle's bus (its samples are late by
#: milliseconds; ``max_delay_s`` covers what is late by design).
CLOCK_RESET_S = 10.0
#: Release order of samples with equal stamps: the IMU, then the aiding, then the DVL (whose epoch
#: takes the aiding released before it).
IMU, AID, DVL = 0, 1, 2


@dataclass
class Counts:
    """What the navigator did with its input: samples released in stamp order (``imu``,
    ``dvl``, ``aid``), DVL epochs stepped (``epochs``), samples dropped for being older than what
    was released (``late``), DVL samples dropped because their epoch was not after the last one or
    past ``end`` or the IMU (``skipped``), clock resets back or forward (``resets``), samples put
    back in order (``reordered``); samples dropped at the door (``dvlprob.nav.checks``) for a
    value or stamp that is not finite (``nonfinite``), beyond the sensor's range
    (``out_of_range``) or a repeated stamp (``repeated``); IMU gaps bridged (``gaps``), DVL gaps
    (``dvl_gaps``), DVL updates refused by the innovation gate (``gated``) and aiding measurements
    not applied (``refused``: gated, or not usable)."""

    imu: int = 0
    dvl: int = 0
    aid: int = 0
    epochs: int = 0
    late: int = 0
    skipped: int = 0
    resets: int = 0
    reordered: int = 0
    nonfinite: int = 0
    out_of_range: int = 0
    repeated: int = 0
    gaps: int = 0
    dvl_gaps: int = 0
    gated: int = 0
    refused: int = 0

    def faults(self) -> dict[str, int]:
        """The counts of what was wrong with the input, where any was (for metrics.json)."""
        return {k: v for k, v in vars(self).items() if k in FAULTS and v}

    def as_json(self) -> dict[str, int]:
        return dict(vars(self))


@dataclass
class Pending:
    """A released DVL sample waiting for the IMU to cover its epoch: its stamp, its index among
    the DVL samples, its measurement model and the aiding released before it."""

    t: float
    ping: int
    m: Measurement
    aids: list[Measurement]


@dataclass
class Navigator:
    """The filter ``filt`` fed sample by sample from ``start`` (module docstring).

    ``dvl_model(beams, velocity, covariance)`` makes one DVL sample's measurement model (for
    ``push_dvl``); ``aiding`` gives the noise of pushed depths and fixes; DVL epochs after ``end``
    [s] are skipped (the batch run's end of GT)."""

    filt: INSDVLFilter
    start: NavState
    dvl_model: Callable[..., Measurement] | None = None
    aiding: AidingSensors = field(default_factory=AidingSensors)
    max_delay_s: float = 0.0
    end: float | None = None
    limits: SampleLimits = field(default_factory=SampleLimits)

    def __post_init__(self) -> None:
        self.filt.start(self.start)
        self.counts = Counts()
        self.checks = SampleChecks(self.counts, self.limits)
        self.imu_cadence, self.dvl_cadence = Cadence(), Cadence()  # of the released samples
        self.newest = -np.inf  # the newest stamp pushed
        self.released = -np.inf  # the newest stamp released
        self.queue: list[tuple[float, int, int, tuple]] = []  # (stamp, order, sequence, sample)
        self.sequence = 0
        self._clear_imu()
        self.pending: deque[Pending] = deque()
        self.depth: Measurement | None = None  # the newest depth released since the last DVL sample
        self.fixes: list[Measurement] = []

    # --- input ---------------------------------------------------------------------------
    def push_imu(self, t, acc, gyro) -> list[Epoch]:
        """IMU samples at stamps t (K,) or one: the mean specific force ``acc`` and angular rate
        ``gyro`` (K, 3) or (3,) over the interval that ends at each stamp (``IMUData``). Returns
        the epochs this completes."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        acc, gyro = np.atleast_2d(np.asarray(acc, dtype=float)), np.atleast_2d(np.asarray(gyro, dtype=float))
        keep = self.checks.imu(t, acc, gyro)
        if not keep.all():
            t, acc, gyro = t[keep], acc[keep], gyro[keep]
        dt = np.diff(t)
        if self.max_delay_s == 0.0 and not self.queue and len(t) and t[0] >= self.released and (dt >= 0).all() \
                and (t[-1] <= self.newest + CLOCK_RESET_S or not np.isfinite(self.newest)) and (dt <= CLOCK_RESET_S).all():
            self.newest = max(self.newest, float(t[-1]))  # in order already: released as a block
            return self._release_imu(t, acc, gyro)
        out: list[Epoch] = []
        for k in range(len(t)):
            out += self._push(float(t[k]), IMU, (acc[k], gyro[k]))
        return out

    def push_dvl(self, t: float, beams: np.ndarray | None = None, velocity: np.ndarray | None = None,
                 covariance: np.ndarray | None = None) -> list[Epoch]:
        """One DVL sample stamped t [s] (when it measures, on the mission's clock): its beams (4,)
        [m/s] (NaN: not received), and the velocity (3,) and covariance (3, 3) the DVL reports where
        it does; ``dvl_model`` makes its measurement when it is released. A beam or velocity
        beyond the DVL's range is not received (``SampleChecks.dvl``)."""
        t = float(t)
        if not self.checks.stamp("dvl", t):
            return []
        beams, velocity = self.checks.dvl(t, beams, velocity)
        return self._push(t, DVL, ("raw", beams, velocity, covariance))

    def push_measurement(self, t: float, m: Measurement) -> list[Epoch]:
        """A DVL sample stamped t [s] as a measurement model already made (``dvlprob.nav.measurements``)."""
        t = float(t)
        if not (self.checks.stamp("dvl", t) and self.checks.measurement("DVL", t, m)):
            return []
        return self._push(t, DVL, ("model", m))

    def push_depth(self, t: float, depth_m: float, std_m: float | None = None) -> list[Epoch]:
        """A depth [m] below the surface taken at t [s], std ``std_m`` (default the sensors')."""
        std = self.aiding.depth_std_m if std_m is None else std_m
        return self.push_aid(t, DepthMeasurement(np.array([float(depth_m)]), np.array([[std**2]]), float(t)))

    def push_fix(self, t: float, lat: float, lon: float, std_m: float | None = None) -> list[Epoch]:
        """A horizontal position fix (lat, lon) [rad] taken at t [s], std per axis ``std_m`` [m]
        (default, or NaN: the sensors')."""
        std = self.aiding.fix_std_m if std_m is None or not np.isfinite(std_m) else std_m
        return self.push_aid(t, PositionFix(float(lat), float(lon), std**2 * np.eye(2), float(t)))

    def push_aid(self, t: float, m: Measurement) -> list[Epoch]:
        """An aiding measurement model (``dvlprob.nav.aiding``) stamped t [s]."""
        t, stream = float(t), type(m).__name__
        if not (self.checks.stamp(stream, t) and self.checks.measurement(stream, t, m, aid=True)):
            return []
        return self._push(t, AID, (m,))

    def finish(self) -> list[Epoch]:
        """The end of the mission: everything queued released and every DVL epoch the IMU covers
        stepped; later ones are skipped."""
        out = self._release_until(np.inf)
        return out + self._advance(final=True)

    # --- output ---------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """The filter now: its time, nominal state (``nav``: NavState; ``imu_bias`` (6,),
        ``dvl`` (9,)) and P (n, n), a copy."""
        x = self.filt.x
        return {"t": x.nav.t, "nav": copy.deepcopy(x.nav), "imu_bias": x.imu_bias.copy(), "dvl": x.dvl.vector(),
                "P": self.filt.P.copy()}

    def state_dict(self) -> dict[str, Any]:
        """Everything the navigator holds but its components (the filter's state included): a
        checkpoint that ``load_state_dict`` resumes from in a navigator built from the same ones."""
        mine = {k: v for k, v in vars(self).items() if k not in COMPONENTS}
        state = copy.deepcopy(mine)
        state["filter"] = self.filt.state_dict()
        if hasattr(self.dvl_model, "state_dict"):
            state["dvl_model"] = self.dvl_model.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = dict(state)
        self.filt.load_state_dict(state.pop("filter"))
        if "dvl_model" in state:
            self.dvl_model.load_state_dict(state.pop("dvl_model"))
        vars(self).update(copy.deepcopy(state))

    # --- the queue ------------------------------------------------------------------------
    def _push(self, t: float, order: int, sample: tuple) -> list[Epoch]:
        out: list[Epoch] = []
        if t < self.newest - CLOCK_RESET_S:
            self._reset(t)
        elif t > self.newest + CLOCK_RESET_S and np.isfinite(self.newest):  # a clock set forward
            out = self._release_until(np.inf) + self._advance(final=True)
            self._reset(t)
        if t < self.released:
            self.counts.late += 1
            return []
        if t < self.newest:
            self.counts.reordered += 1
        self.newest = max(self.newest, t)
        heapq.heappush(self.queue, (t, order, self.sequence, sample))
        self.sequence += 1
        return out + self._release_until(self.newest - self.max_delay_s)

    def _release_until(self, horizon: float) -> list[Epoch]:
        out: list[Epoch] = []
        while self.queue and self.queue[0][0] <= horizon:
            t, order, _, sample = heapq.heappop(self.queue)
            self.released = t
            if order == IMU:
                out += self._release_imu(np.array([t]), sample[0][None], sample[1][None])
            elif order == AID:
                self._release_aid(sample[0])
            else:
                out += self._release_dvl(t, sample)
        return out

    def _reset(self, t: float) -> None:
        """A clock reset at stamp t, back or forward: the IMU released so far integrated, the
        queues emptied (their samples counted late) and the filter's state kept, its time moved to
        one nominal IMU interval before t."""
        log.warning("navigator: stamp %.3f s is %.1f s %s the newest one (%.3f s): a clock reset; the state is "
                    "kept from %.3f s, %d queued samples dropped", t, abs(self.newest - t),
                    "behind" if t < self.newest else "ahead of", self.newest, self.filt.x.nav.t,
                    len(self.queue) + len(self.pending))
        if len(self.imu_t) and self.imu_t[-1] > self.filt.x.nav.t:  # the IMU released before the reset
            self.filt.coast(IMUData(self.imu_t, self.imu_acc, self.imu_gyro), float(self.imu_t[-1]))
        self.counts.resets += 1
        self.counts.late += len(self.queue) + len(self.pending)
        self.queue.clear()
        self.pending.clear()
        self.depth, self.fixes = None, []
        self._clear_imu()
        self.filt.x.nav.t = t - (self.imu_cadence.dt or 0.0)  # the next sample integrates one interval
        self.newest = self.released = t
        self.imu_cadence.last = self.dvl_cadence.last = -np.inf

    # --- released in stamp order -----------------------------------------------------------
    def _release_imu(self, t: np.ndarray, acc: np.ndarray, gyro: np.ndarray) -> list[Epoch]:
        """IMU samples in stamp order into the buffer, the epochs they complete stepped; at an
        interval over ``GAP_INTERVALS`` nominal ones the gap is bridged first (``_bridge``)."""
        if not len(t):
            return []
        self.released = max(self.released, float(t[-1]))
        last = self.imu_cadence.last
        gaps = self.imu_cadence.gaps(t)
        out: list[Epoch] = []
        starts = sorted({0, *gaps})
        for lo, hi in zip(starts, [*starts[1:], len(t)]):
            if lo in gaps:
                out += self._bridge(float(t[lo - 1]) if lo else last, float(t[lo]))
            out += self._append_imu(t[lo:hi], acc[lo:hi], gyro[lo:hi])
        return out

    def _append_imu(self, t: np.ndarray, acc: np.ndarray, gyro: np.ndarray) -> list[Epoch]:
        self.counts.imu += len(t)
        self.imu_t = np.concatenate([self.imu_t, t])
        self.imu_acc = np.concatenate([self.imu_acc, acc])
        self.imu_gyro = np.concatenate([self.imu_gyro, gyro])
        if not self.pending:  # nothing reads the samples up to the filter's time (``window_steps``)
            self._trim()
        return self._advance()

    def _bridge(self, t_last: float, t_next: float) -> list[Epoch]:
        """An IMU gap from the last sample ``t_last`` to ``t_next``: the epochs the IMU before it covers
        stepped, those inside it coasted to and updated (``INSDVLFilter.coast_step``: the DVL's
        velocity and aiding on the held attitude), and the filter coasted on to one nominal
        interval before ``t_next``, where the IMU takes it up again."""
        filt, target = self.filt, t_next - self.imu_cadence.dt
        if not self.counts.gaps:
            log.warning("navigator: no IMU from %.3f to %.3f s: the gap is bridged on the DVL and the aiding, P grown "
                        "(INSDVLFilter.coast); further gaps are counted, not logged", t_last, t_next)
        self.counts.gaps += 1
        out: list[Epoch] = []
        imu = IMUData(self.imu_t, self.imu_acc, self.imu_gyro)
        while self.pending and filt.epoch(self.pending[0].t) <= target:
            p = self.pending.popleft()
            epoch = filt.epoch(p.t)
            if not filt.x.nav.t < epoch or (self.end is not None and epoch > self.end):
                self.counts.skipped += 1
                continue
            step = filt.step if epoch <= t_last else filt.coast_step
            out.append(self._stepped(p, step(imu, epoch, p.ping, p.m, p.aids)))
        if filt.x.nav.t < target:
            filt.coast(imu, target)
        self._clear_imu()
        return out

    def _release_aid(self, m: Measurement) -> None:
        self.counts.aid += 1
        if isinstance(m, DepthMeasurement):
            self.depth = m
        else:
            self.fixes.append(m)

    def _release_dvl(self, t: float, sample: tuple) -> list[Epoch]:
        last = self.dvl_cadence.last
        if self.dvl_cadence.gaps(np.array([t])):
            if not self.counts.dvl_gaps:
                log.warning("navigator: no DVL from %.3f to %.3f s; further DVL gaps are counted, not logged", last, t)
            self.counts.dvl_gaps += 1
        m = sample[1] if sample[0] == "model" else self.dvl_model(*sample[1:])
        aids = ([self.depth] if self.depth is not None else []) + self.fixes
        self.depth, self.fixes = None, []
        self.pending.append(Pending(t, self.counts.dvl, m, aids))
        self.counts.dvl += 1
        return self._advance()

    def _advance(self, final: bool = False) -> list[Epoch]:
        """Step every pending DVL sample whose epoch the IMU covers, in order."""
        out: list[Epoch] = []
        filt = self.filt
        while self.pending:
            p = self.pending[0]
            epoch = filt.epoch(p.t)
            last = self.imu_t[-1] if len(self.imu_t) else -np.inf
            if not filt.x.nav.t < epoch or (self.end is not None and epoch > self.end) or (final and epoch > last):
                self.pending.popleft()
                self.counts.skipped += 1
                continue
            if not final and last < filt.imu_needed(epoch):
                break
            self.pending.popleft()
            out.append(self._stepped(p, filt.step(IMUData(self.imu_t, self.imu_acc, self.imu_gyro), epoch, p.ping, p.m,
                                                  p.aids)))
            self._trim()
        return out

    def _stepped(self, p: Pending, e: Epoch) -> Epoch:
        """Count a stepped epoch: its DVL update refused by the gate (``gated``), its aids not
        applied (``refused``: gated, or not usable)."""
        self.counts.epochs += 1
        self.counts.gated += e.status == "gated"
        self.counts.refused += len(p.aids) - len(e.aids)
        return e

    def _clear_imu(self) -> None:
        """An empty IMU buffer."""
        self.imu_t, self.imu_acc, self.imu_gyro = np.empty(0), np.empty((0, 3)), np.empty((0, 3))

    def _trim(self) -> None:
        """Keep the IMU after the filter's time: what its next window reads (``window_steps``)."""
        keep = int(np.searchsorted(self.imu_t, self.filt.x.nav.t, side="right"))
        self.imu_t, self.imu_acc, self.imu_gyro = self.imu_t[keep:], self.imu_acc[keep:], self.imu_gyro[keep:]


def stamp_order(imu_t: np.ndarray, t_dvl: np.ndarray, aids: list[Measurement]) -> Iterator[tuple[int, int | slice]]:
    """A trajectory's samples in the order a vehicle would push them: ``(IMU, slice)`` for a block
    of IMU samples at stamps imu_t (K,), ``(AID, k)`` for ``aids[k]`` at its own time ``m.t``,
    ``(DVL, j)`` for the DVL sample at t_dvl[j]; at equal stamps the IMU first, then the aiding,
    then the DVL (the release order)."""
    events = sorted([(float(m.t), AID, k) for k, m in enumerate(aids)] + [(float(t), DVL, j) for j, t in enumerate(t_dvl)])
    sent = 0
    for t, kind, i in events:
        upto = int(np.searchsorted(imu_t, t, side="right"))
        if upto > sent:
            yield IMU, slice(sent, upto)
            sent = upto
        yield kind, i
    if sent < len(imu_t):
        yield IMU, slice(sent, len(imu_t))


#: The navigator's parts that a checkpoint does not hold (it is resumed by one built from them).
COMPONENTS = ("filt", "start", "dvl_model", "aiding", "max_delay_s", "end", "limits")
#: ``Counts`` of what was wrong with the input.
FAULTS = (*KINDS, "gaps", "dvl_gaps", "resets", "late")
