"""The filter over one trajectory, and the smoother when asked: from GT at its first covered
epoch, through one DVL measurement model per ping (with the motion constraint below pings of
fewer than 3 beams), and the aiding sensors simulated from GT. Shared by the scored runs
(``dvlprob.run.scores``) and the self-supervised labels (``dvlprob.labels``). The batch run is
the navigator's (``dvlprob.nav.navigator``): the trajectory's samples pushed in stamp order. A
process makes each filter run once (``dvlprob.memo``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dvlprob import memo
from dvlprob.data.trajectory import Trajectory
from dvlprob.nav import aiding
from dvlprob.nav.aiding import AidingSensors
from dvlprob.nav.checks import SampleLimits
from dvlprob.nav.ekf import INSDVLFilter, Measurement
from dvlprob.nav.ins import NavState, first_epoch
from dvlprob.nav.measurements import DVLMeasurement, MotionConstraint, constrain
from dvlprob.nav.navigator import AID, IMU, Navigator, stamp_order
from dvlprob.nav.results import EKFResult, Solution
from dvlprob.nav.smoother import FixedLagSmoother, smooth
from dvlprob.nav.states import StateLayout
from dvlprob.earth import geodetic_offset
from dvlprob.rotations import euler_to_dcm
from dvlprob.timings import phase


@dataclass(frozen=True)
class FilterSetup:
    """What a navigation run is made of besides its data (``dvlprob.build.filter_setup`` makes it
    from the ``ekf`` group): the error state ``layout``, the covariance interval [s] and the
    innovation gate's probability (None: off) of ``INSDVLFilter``; the motion constraint's body
    y, z std [m/s] and correlation time [s] (``MotionConstraint.from_statistics``; None: off); the
    aiding sensors; whether the RTS smoother runs, over the whole mission or with a fixed lag [s]
    (``smoother_lag_s``, ``FixedLagSmoother``); the sensors' ranges (``limits``)."""

    layout: StateLayout
    covariance_interval_s: float = 1.0
    gate_probability: float | None = None
    constraint: tuple[tuple[float, float], tuple[float, float]] | None = None
    aiding: AidingSensors = field(default_factory=AidingSensors)
    smoother: bool = False
    smoother_lag_s: float | None = None
    #: What a sample may be at the navigator's door (``dvlprob.nav.checks``).
    limits: SampleLimits = field(default_factory=SampleLimits)

    def filter(self) -> INSDVLFilter:
        """A new filter of this setup."""
        return INSDVLFilter(self.layout, self.covariance_interval_s, self.gate_probability)

    def motion_constraint(self, dt: float) -> MotionConstraint | None:
        """The motion constraint over a ping interval dt [s], or None when off."""
        return None if self.constraint is None else MotionConstraint.from_statistics(*self.constraint, dt)


def simulate_aiding(traj: Trajectory, setup: FilterSetup, rng: np.random.Generator) -> list[Measurement] | None:
    """The aiding of ``setup.aiding`` at the trajectory's DVL epochs (when its samples measure),
    from GT with the noise of ``rng`` (``aiding.simulate``), or a mission without GT its own
    recorded depth and fixes (``aiding.recorded``), each at its own time; None without aiding."""
    if not setup.aiding.sensors:
        return None
    if traj.gt is None:
        return aiding.recorded(traj, setup.aiding)
    return [m for ms in aiding.simulate(traj.gt_at_pings, setup.aiding, rng) for m in ms]


@dataclass(frozen=True)
class Start:
    """How a run starts a mission (``start_state``): from GT where it has GT, else at its first fix
    or ``position`` [lat_deg, lon_deg, alt_m] (``data.start``), with the IMU's attitude or a static
    alignment at ``heading_deg`` (``data.start_heading_deg``), the DVL's velocity turned by
    ``C_bd`` (C_b^d, the mount's)."""

    position: tuple[float, ...] | None = None
    heading_deg: float | None = None
    C_bd: np.ndarray | None = None

    def state(self, traj: Trajectory) -> NavState:
        """The filter's start on ``traj``."""
        return start_state(traj, None if self.position is None else list(self.position), self.heading_deg, self.C_bd)


#: Seconds of IMU samples a static alignment averages (roll and pitch from the specific force,
#: Groves 2013, sec. 14.2.1): a vehicle at rest on deck or at the surface before a dive.
STATIC_ALIGNMENT_S = 10.0


def start_state(traj: Trajectory, start: list[float] | None = None, heading_deg: float | None = None,
                C_bd: np.ndarray | None = None) -> NavState:
    """Where the filter starts: GT's state at the first epoch the IMU covers, or for a mission
    without GT ``start_without_gt`` (``data.start``, ``data.start_heading_deg``, the DVL's C_b^d)."""
    if traj.gt is not None:
        return NavState.from_ground_truth(traj.gt, first_epoch(traj.imu, traj.gt))
    return start_without_gt(traj, start, heading_deg, C_bd)


def start_without_gt(traj: Trajectory, start: list[float] | None = None, heading_deg: float | None = None,
                     C_bd: np.ndarray | None = None) -> NavState:
    """A mission without GT starts at its first DVL epoch the IMU covers (as ``ins.first_epoch``
    for GT; sample 0 covers one interval before its stamp), t0: at the position fix nearest to t0
    in time carried to t0 by the DVL's velocity over the interval between them (``carry``; else
    at ``start``, [lat_deg, lon_deg, alt_m], ``data.start``), at its depth there when it has a
    depth sensor, with the IMU's own attitude (else a static alignment over the first
    ``STATIC_ALIGNMENT_S``, heading ``heading_deg``, ``data.start_heading_deg``) and the velocity of
    the first DVL sample that has one, from the DVL frame (``C_bd``, C_b^d; default the body's) into
    NED (its lever-arm term, w x l, left out: the start's velocity std covers it). A ValueError
    names the key it lacks."""
    epochs = traj.dvl.epochs
    covered = np.flatnonzero(epochs >= traj.imu.t[0] - np.median(np.diff(traj.imu.t[:100])))
    if not covered.size:
        raise ValueError(f"trajectory {traj.label}: no DVL epoch inside the IMU's span")
    t0 = float(epochs[covered[0]])
    if traj.fixes is None and start is None:
        raise ValueError(f"trajectory {traj.label} has no GT and no position fix: give data.start=[lat_deg,lon_deg,alt_m]")
    k = min(int(np.searchsorted(traj.imu.t, t0)), len(traj.imu.t) - 1)
    if traj.imu.euler is not None:
        euler = traj.imu.euler[k]
    elif heading_deg is not None:
        f = traj.imu.acc[traj.imu.t <= traj.imu.t[0] + STATIC_ALIGNMENT_S].mean(0)  # f^b = -C_n^b g^n at rest
        euler = np.array([np.arctan2(-f[1], -f[2]), np.arctan2(f[0], np.hypot(f[1], f[2])), np.deg2rad(heading_deg)])
    else:
        raise ValueError(f"trajectory {traj.label}: its IMU gives no orientation; give data.start_heading_deg "
                         "(static alignment)")
    C = euler_to_dcm(euler)
    C_bd = np.eye(3) if C_bd is None else C_bd
    if traj.fixes is not None:
        f = int(np.argmin(np.abs(traj.fixes.t - t0)))
        pos = np.array([traj.fixes.lat[f], traj.fixes.lon[f], traj.fixes.alt[f]])
        pos = pos + geodetic_offset(pos, carry(traj, float(traj.fixes.t[f]), t0, C, C_bd))
    else:
        pos = np.array([np.deg2rad(start[0]), np.deg2rad(start[1]), float(start[2])])
    if traj.depth is not None:
        pos[2] = -float(np.interp(t0, traj.depth.t, traj.depth.depth))
    finite = covered[np.isfinite(traj.dvl.v[covered]).all(1)]
    v_body = traj.dvl.v[finite[0]] @ C_bd if finite.size else np.zeros(3)
    return NavState(t0, pos, C @ v_body, C)


def carry(traj: Trajectory, t_fix: float, t0: float, C: np.ndarray, C_bd: np.ndarray) -> np.ndarray:
    """The vehicle's displacement (3,) [m, NED] from ``t_fix`` to ``t0`` (either order): the DVL's
    velocity turned into NED (C_b^d ``C_bd``, then the IMU's attitude at each sample where it
    reports one, else ``C``), linear between its finite samples and held beyond them, integrated
    by the trapezoidal rule over the samples between the two times. A fix taken 1 s before the
    start of a vehicle at 2 m/s is 2 m behind it; carried, it is off by the DVL's error over the
    interval and the lever arm's w x l (left out, as at the start's velocity)."""
    epochs, v = traj.dvl.epochs, traj.dvl.v
    ok = np.isfinite(v).all(1)
    if not ok.any() or t_fix == t0:
        return np.zeros(3)
    epochs, v_body = epochs[ok], v[ok] @ C_bd
    if traj.imu.euler is not None:
        k = np.clip(np.searchsorted(traj.imu.t, epochs), 0, len(traj.imu.t) - 1)
        v_ned = np.einsum("kij,kj->ki", euler_to_dcm(traj.imu.euler[k]), v_body)
    else:
        v_ned = v_body @ C.T
    lo, hi = min(t_fix, t0), max(t_fix, t0)
    t = np.concatenate([[lo], epochs[(epochs > lo) & (epochs < hi)], [hi]])
    at = np.column_stack([np.interp(t, epochs, v_ned[:, i]) for i in range(3)])
    d = np.sum(0.5 * (at[1:] + at[:-1]) * np.diff(t)[:, None], axis=0)
    return d if t0 > t_fix else -d


#: Bytes of solutions a process keeps (``navigate``): a 400 s trajectory's filter and smoother
#: hold ~10 MB (P, P before the update and Phi per epoch, and the smoothed P), so this keeps a
#: job's yardsticks and the labels of its training trajectories.
REMEMBERED_BYTES = 256 * 2**20
solutions = memo.Remembered(REMEMBERED_BYTES)


def navigate(traj: Trajectory, measurements: list[DVLMeasurement], setup: FilterSetup,
             aids: list[Measurement] | None = None, start: NavState | None = None
             ) -> tuple[EKFResult, Solution | None]:
    """The filter of ``setup`` over the trajectory from ``start`` (default ``start_state``), with
    the motion constraint on pings whose DVL model has fewer than 3 beams and the aiding ``aids``
    (each at its own time ``m.t``); and its RTS-smoothed solution when ``setup.smoother`` (else
    None). A run this process made from the same inputs is not made again: a copy of it is returned."""
    return solutions.get((traj, measurements, setup, aids, start), lambda: run_filter(traj, measurements, setup, aids, start))


def run_filter(traj: Trajectory, measurements: list[DVLMeasurement], setup: FilterSetup,
               aids: list[Measurement] | None = None, start: NavState | None = None
               ) -> tuple[EKFResult, Solution | None]:
    """What ``navigate`` computes, every time: the trajectory's IMU, DVL models (at their epochs,
    ``DVLData.epochs``) and aiding pushed into a ``Navigator`` in stamp order."""
    if start is None:
        start = start_state(traj)
    constraint = setup.motion_constraint(float(np.median(np.diff(traj.dvl.t))))
    if constraint is not None:
        measurements = constrain(measurements, constraint)
    with phase("filter"):
        # not past GT, where nothing would judge the epoch (as ``Trajectory.with_dvl_time_offset``
        # drops a sample whose known offset puts it there): a clock-offset state moves the epochs
        navigator = Navigator(setup.filter(), start, aiding=setup.aiding, end=traj.gt.t[-1] if traj.gt is not None else None,
                              limits=setup.limits)
        epochs = feed(navigator, traj.imu, traj.dvl.epochs, measurements, aids or [])
        res = EKFResult.of(epochs, navigator.filt.layout, start)
        res.counts.update(navigator.counts.faults())
    if not len(res.t):
        raise ValueError(f"trajectory {traj.label}: no DVL epoch ({traj.dvl.epochs[0]:.1f}-{traj.dvl.epochs[-1]:.1f} s) "
                         f"lies inside the IMU's span ({traj.imu.t[0]:.1f}-{traj.imu.t[-1]:.1f} s): nothing to filter")
    with phase("smoother"):
        if not setup.smoother:
            return res, None
        if setup.smoother_lag_s is None:
            return res, smooth(res)
        smoother = FixedLagSmoother(setup.smoother_lag_s, res.layout, start)
        return res, Solution.of([s for e in epochs for s in smoother.push(e)] + smoother.finish(), res.layout.n)


def feed(navigator: Navigator, imu, t_dvl: np.ndarray, measurements: list[Measurement], aids: list[Measurement]
         ) -> list:
    """Push a trajectory's samples into ``navigator`` in stamp order (``stamp_order``), as a vehicle
    would: the IMU in blocks, the DVL models at their stamps t_dvl (E,), the aiding at their own
    times, then ``finish``. Returns the navigator's epochs."""
    out = []
    for kind, i in stamp_order(imu.t, t_dvl, aids):
        if kind == IMU:
            out += navigator.push_imu(imu.t[i], imu.acc[i], imu.gyro[i])
        elif kind == AID:
            out += navigator.push_aid(aids[i].t, aids[i])
        else:
            out += navigator.push_measurement(t_dvl[i], measurements[i])
    return out + navigator.finish()
