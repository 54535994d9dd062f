"""The installation a run uses, found before anything pairs a DVL sample or an IMU sample with
GT: GT's velocity made to agree with GT's own positions (``data.gt_velocity``), where GT's
reference point is (``data.installation``), and each trajectory's DVL clock offset d against GT
and the IMU (the DVL sample stamped t measures the velocity at t + d, ``DVLData.time_offset``;
``data.dvl_time_offsets``).

GT's velocity and GT's positions do not agree on A-KIT: the rate of GT's positions is GT's
velocity scaled by -0.8% to +0.5% and turned by -0.2 to +0.1 deg, different per trajectory.
Against GT's velocity the recorded DVL's along-track scale then reads -0.4% to +0.8%; against
GT's track it is +0.18% to +0.31% on 1-10, 12 and 13 (0.41% on 11) and its yaw -0.16 to -0.26 deg:
one sensor error, as a DVL has, and GT's velocity the part that varies. ``track`` scales and turns
GT's horizontal velocity per trajectory onto the track (``GroundTruth.track_fit``) before anything
uses it, the position fixes of the post-processing being the absolute reference (a DVL is
calibrated against a position-fixed track, Joyce 1989, Kinsey & Whitcomb 2007).

Three points of the vehicle matter: the IMU's (the INS's), the DVL's (``dvl.lever_arm_m`` from
the IMU, used by the filter) and GT's reference point (``data.gt_lever_arm_m`` from the IMU). GT is
moved to the IMU's point before use (``Trajectory.with_gt_at_imu``), so that the filter starts at
and is scored against the point it navigates. Eq. (1) of ``dvlprob.calibration.calibrate`` sees the DVL
against GT, so it finds the DVL's point from GT's, ``dvl.lever_arm_m - data.gt_lever_arm_m``;
``calibrated`` sets GT's point from it and the configured DVL lever arm. On A-KIT it is 1.9 m:
the filter's NIS on the turning trajectories is 1.2-1.9 with the DVL at the IMU and 70-96 with
the 1.9 m as the DVL's lever arm, so the DVL sits at the IMU's point (the rebuilt IMU files'
point) and GT's reference point 1.9 m ahead (``docs/data.md``).

The clock offsets:

- ``none``: one clock, d = 0 (the paper's setup);
- ``gt``: eq. (1) fitted on the training trajectories for the installation (scale factor,
  mounting, lever arm) and every training trajectory's d, then each other trajectory's d under
  that installation; a data-preparation step, as the IMU files' clock fix was (A-KIT's
  PROVENANCE.md);
- ``imu``: from the recorded DVL and the IMU alone (GT gives only the start), offline: the DVL
  velocity differenced over two intervals against the IMU's body acceleration integrated over
  the same window at t + d,

      v_d(t_k+1) - v_d(t_k-1) = int_{t_k-1 + d}^{t_k+1 + d} (f + C^T g - w x v^b) dt + (w(t_k+1 + d) - w(t_k-1 + d)) x l   (2)

  with roll, pitch and v^b from the RTS-smoothed INS/DVL filter aided by the recorded DVL (no
  clock offset, no GT), d by a grid and Brent's method over the windows where every sample is
  finite (no robust rejection: the informative windows, turn entries and speed changes, are the
  tail of the residuals; a DVL sample beyond ``dvl.max_speed_mps`` is missing); a constant
  velocity error (lever arm, misalignment, scale at constant speed) drops out of the
  difference, so d is told by the changes of the motion (speed changes, turn entries). The
  filter's own clock-offset state (``ekf.dvl_states: time_offset``) refines it online, or finds it
  alone from its 1 s prior: each ping updates at its stamp plus the offset estimated so far, H
  from the INS's body acceleration (``dvlprob.nav.ekf.INSDVLFilter.run``); on 48 simulated
  missions it ends within 3 sigma of the truth on every one, its std at the Cramer-Rao bound of
  the motion (tests/test_dvl_states.py). Where the motion does not observe d (a straight leg at
  constant speed) its std says so, and there d hardly matters.

With ``calibrated``, each trajectory's own lever arm is tested against the common one
(``dvlprob.calibration.acceptance``); a trajectory whose own data reject it at 99% keeps GT at its
configured point (``data.gt_lever_arm_m``), and metrics.json's ``installation`` says so
(``installation_test``, ``not_moved``): on A-KIT, trajectory 13.

``dvl.time_offset_s`` is added to each (a vehicle's installation value). The mounting stays
``dvl.mounting_deg``: the recorded DVL's misalignment is its own error, which estimators are judged
on removing (``docs/data.md``).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from dvlprob import earth
from dvlprob.calibration.ar1 import identify
from dvlprob.calibration.calibrate import OFFSET_STEP_S, Calibration, cached_calibration, minimise_offset, offsets_given
from dvlprob.data.trajectory import GroundTruth, Trajectory
from dvlprob.dvl import ls_covariance
from dvlprob.calibration.acceptance import REJECT_P, installation_tests
from dvlprob.nav.measurements import DVLMount, velocity_updates
from dvlprob.nav.mission import FilterSetup, Start, navigate
from dvlprob.rotations import cross, euler_to_dcm

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TimeOffset:
    """A trajectory's DVL clock offset [s], its standard error and where it comes from."""

    value: float
    std: float
    source: str

    def as_json(self) -> dict[str, float | str]:
        return {"value": self.value, "std": self.std, "source": self.source}


@dataclass(frozen=True)
class Installation:
    """What a run uses of the installation: GT's reference point from the IMU (3,) [m] and where
    it comes from, each trajectory's DVL clock offset, and with ``data.gt_velocity=track`` each
    trajectory's factor (s, psi) that puts GT's velocity on GT's track (``GroundTruth.track_fit``)."""

    gt_lever_arm: np.ndarray
    source: str
    offsets: dict[int, TimeOffset]
    gt_velocity: dict[int, tuple[float, float]] = dataclasses.field(default_factory=dict)
    #: With ``data.installation=calibrated``: each trajectory's test of the common installation
    #: (``dvlprob.calibration.acceptance``), and GT's configured point (``data.gt_lever_arm_m``), which
    #: a trajectory that rejects it keeps.
    tests: dict[int, dict[str, object]] = dataclasses.field(default_factory=dict)
    configured_gt_lever_arm: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))

    @property
    def not_moved(self) -> list[int]:
        """The trajectories whose own data reject the common installation: GT stays at its configured point."""
        return [n for n, r in self.tests.items() if r["rejects_common"]]

    def gt_lever_arm_of(self, number: int) -> np.ndarray:
        return self.configured_gt_lever_arm if number in self.not_moved else self.gt_lever_arm

    def as_json(self) -> dict[str, object]:
        track = {str(n): {"scale": s, "turn_deg": float(np.rad2deg(a))} for n, (s, a) in self.gt_velocity.items()}
        tests = {"installation_test": {str(n): r for n, r in self.tests.items()}, "not_moved": self.not_moved}
        return {"gt_lever_arm_m": [float(x) for x in self.gt_lever_arm], "source": self.source,
                **({"gt_velocity_on_track": track} if track else {}), **(tests if self.tests else {})}

    def prepared(self, trajectories: list[Trajectory]) -> list[Trajectory]:
        """The trajectories as every part of the run uses them: GT's velocity on its track
        (``on_track``, where there is a factor), GT at the IMU's point (``gt_lever_arm_of``) and the DVL
        at stamp + its offset (``Trajectory.with_gt_at_imu``, ``with_dvl_time_offset``)."""
        out = []
        for t in trajectories:
            t = on_track(t, self.gt_velocity).with_gt_at_imu(self.gt_lever_arm_of(t.key))
            d = self.offsets[t.key].value
            out.append(t.with_dvl_time_offset(d) if d else t)
        return out


@dataclass(frozen=True)
class IMUOffsetFit:
    """What ``imu_time_offset`` navigates with: the DVL's ``mount`` and LS's R from the beam
    geometry ``T`` and noise std [m/s], the filter's ``setup`` (velocity update, no DVL state, no
    aiding, smoothed) and its ``start``."""

    mount: DVLMount
    T: np.ndarray
    noise_std: float
    setup: FilterSetup
    start: Start


@dataclass(frozen=True)
class InstallationFit:
    """How a run finds its installation (module docstring): GT's velocity on its track
    (``on_track``, ``data.gt_velocity=track``); GT's point calibrated (``calibrated``,
    ``data.installation``) from the DVL's ``dvl_lever_arm`` (``dvl.lever_arm_m``), else the
    configured ``gt_lever_arm`` (``data.gt_lever_arm_m``); the clock offsets of ``offsets``
    (``data.dvl_time_offsets``: none, gt, imu; the ``imu`` fit by ``imu_fit``) plus
    ``constant_offset_s`` (``dvl.time_offset_s``); calibrations cached in ``cache_dir``."""

    dvl_lever_arm: np.ndarray
    gt_lever_arm: np.ndarray
    imu_fit: IMUOffsetFit
    offsets: str = "none"
    constant_offset_s: float = 0.0
    calibrated: bool = False
    on_track: bool = False
    cache_dir: str | None = None


def fit(how: InstallationFit, train: list[Trajectory], others: list[Trajectory]) -> Installation:
    """GT's velocity on its track (first: everything else is fitted against it), GT's reference
    point and each trajectory's offset, by ``how``; ``train`` are the trajectories a calibration
    against GT is fitted on. One calibration serves both."""
    mode, constant = how.offsets, float(how.constant_offset_s)
    everyone = train + [t for t in others if t.key not in {u.key for u in train}]
    track = track_factors(how.on_track, everyone)
    train, everyone = [on_track(t, track) for t in train], [on_track(t, track) for t in everyone]
    calibrated = how.calibrated
    # the lever arm and the offsets are confounded in steady turns (v omega d = omega l_x): one is
    # fitted with the other, unless the run has one clock
    cal: Calibration | None = (cached_calibration(how.cache_dir, train, mode != "none") if calibrated or mode == "gt"
                                else None)
    gt_lever = how.dvl_lever_arm - cal.lever_arm if calibrated else how.gt_lever_arm
    source = (f"calibrated on trajectories {[t.key for t in train]}, the DVL at dvl.lever_arm_m" if calibrated
              else "data.gt_lever_arm_m")
    tests = {}
    if calibrated:
        log.info("GT's reference point from the IMU (%s) [m]: %s", source, " ".join(f"{x:.3f}" for x in gt_lever))
        tests = installation_tests(how.cache_dir, [t for t in everyone if t.gt is not None], cal,
                                   [t.key for t in train], mode != "none")
    at = Installation(gt_lever, source, {}, track, tests, how.gt_lever_arm)
    if at.not_moved:
        log.warning("trajectories %s reject the common installation at %g%% (their own lever arm): GT stays at "
                    "data.gt_lever_arm_m there", at.not_moved, 100 * (1 - REJECT_P))
    no_gt = [t for t in everyone if t.gt is None]
    if mode == "gt":
        found = offsets_given(cal, [t for t in everyone if t.gt is not None])
        if no_gt:  # nothing to fit against: the IMU's offset, and said so
            log.warning("data.dvl_time_offsets=gt: trajectories %s have no GT; their DVL clock offsets are the IMU's "
                        "(imu mode)", [t.key for t in no_gt])
            found |= {t.key: imu_time_offset(t, how.imu_fit) for t in no_gt}
    elif mode == "imu":
        found = {t.key: imu_time_offset(t.with_gt_at_imu(at.gt_lever_arm_of(t.key)), how.imu_fit)
                 for t in everyone}
    else:
        found = {t.key: (0.0, 0.0) for t in everyone}
    origin = mode + (f" + dvl.time_offset_s={constant:g}" if constant else "")
    offsets = {n: TimeOffset(d + constant, sd, origin) for n, (d, sd) in found.items()}
    if mode != "none":
        log.info("DVL clock offsets (%s) [s]: %s", origin, ", ".join(f"{n}: {o.value:.3f} +- {o.std:.3f}"
                                                                   for n, o in offsets.items()))
    return dataclasses.replace(at, offsets=offsets)


def track_factors(on: bool, trajectories: list[Trajectory]) -> dict[int, tuple[float, float]]:
    """When ``on`` (``data.gt_velocity=track``), each trajectory's factor (s, psi) that puts GT's
    velocity on GT's track (``GroundTruth.track_fit``, logged), else none."""
    if not on:
        return {}
    track = {t.key: t.gt.track_fit() for t in trajectories if t.gt is not None}
    log.info("GT's velocity on its track (scale [%%], turn [deg]): %s",
             ", ".join(f"{n}: {100 * s:+.2f} {np.rad2deg(a):+.3f}" for n, (s, a) in track.items()))
    return track


def on_track(traj: Trajectory, factors: dict[int, tuple[float, float]]) -> Trajectory:
    """The trajectory with GT's velocity on its track where ``factors`` (``track_factors``) has its
    factor, else as it is."""
    if traj.key not in factors:
        return traj
    return dataclasses.replace(traj, gt=traj.gt.velocity_turned(*factors[traj.key]))


def imu_time_offset(traj: Trajectory, how: IMUOffsetFit) -> tuple[float, float]:
    """``imu``: d [s] and its standard error by eq. (2) (module docstring), navigated as ``how`` says."""
    mount = how.mount
    R = ls_covariance(np.ones((len(traj.dvl.v), 4)), how.T, how.noise_std)
    _, nav = navigate(traj, velocity_updates(traj.dvl.v, R, mount), how.setup, start=how.start.state(traj))
    solution = GroundTruth(t=nav.t, lat=nav.pos[:, 0], lon=nav.pos[:, 1], alt=nav.pos[:, 2], v_ned=nav.v_ned,
                           euler=nav.euler)
    fit = AccelerationFit(traj, solution, nav.b_a[-1], nav.b_g[-1], mount)
    d = fit.offset()
    return d, fit.std(d)


class AccelerationFit:
    """Eq. (2) of the module docstring for one trajectory: the DVL's velocity differences (K, 3)
    over two intervals against the integral of the IMU's body acceleration over the window at
    t + d, with roll, pitch and v^b from a navigation ``solution`` (the DVL-aided INS) and the
    IMU less its bias estimates ``b_a``, ``b_g``."""

    def __init__(self, traj: Trajectory, solution: GroundTruth, b_a: np.ndarray, b_g: np.ndarray, mount: DVLMount):
        inside = (traj.imu.t > solution.t[0]) & (traj.imu.t < solution.t[-1])
        self.t_imu = traj.imu.t[inside]
        nav = solution.at(self.t_imu)
        C = euler_to_dcm(nav.euler)
        g_b = np.einsum("eji,ej->ei", C, earth.gravity_ned(nav.lat, nav.alt))
        self.gyro = traj.imu.gyro[inside] - b_g
        a = traj.imu.acc[inside] - b_a + g_b - cross(self.gyro, nav.v_body)
        dt = np.diff(traj.imu.t)[np.flatnonzero(inside) - 1]  # sample k is the mean over (t_k-1, t_k]
        self.t_sum = np.concatenate([[self.t_imu[0] - dt[0]], self.t_imu])
        self.a_sum = np.concatenate([np.zeros((1, 3)), np.cumsum(a * dt[:, None], 0)])
        self.dv = (traj.dvl.v[2:] - traj.dvl.v[:-2]) @ mount.C_bd  # in the body frame
        self.t1, self.t2, self.lever_arm = traj.dvl.t[:-2], traj.dvl.t[2:], mount.lever_arm

    def residual(self, d: float) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (2)'s residual (K', 3) over the windows the IMU covers at offset d, and which (K,)."""
        ok = (self.t1 + d > self.t_sum[0]) & (self.t2 + d < self.t_sum[-1])

        def at(series: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
            return np.stack([np.interp(x, t, series[:, i]) for i in range(3)], -1)

        lo, hi = self.t1[ok] + d, self.t2[ok] + d
        integral = at(self.a_sum, self.t_sum, hi) - at(self.a_sum, self.t_sum, lo)
        lever = cross(at(self.gyro, self.t_imu, hi) - at(self.gyro, self.t_imu, lo), self.lever_arm)
        r = self.dv[ok] - integral - lever
        finite = np.isfinite(r).all(1)
        ok[np.flatnonzero(ok)[~finite]] = False
        return r[finite], ok

    def offset(self) -> float:
        """The d minimising the mean squared residual: a grid over ``OFFSET_RANGE_S``, then
        Brent's method."""
        def cost(d: float) -> float:
            r, _ = self.residual(d)
            return float(np.mean(r**2)) if len(r) else np.inf

        return minimise_offset(cost)

    def std(self, d: float) -> float:
        """d's standard error from the Gauss-Newton normal equation, the derivative of the
        residual in d by central differences, with the residuals' AR(1) effective-sample factor
        (``dvlprob.calibration.ar1``; they are correlated in time, and overlapping windows share samples)."""
        r, ok = self.residual(d)
        plus, ok_p = self.residual(d + OFFSET_STEP_S)
        minus, ok_m = self.residual(d - OFFSET_STEP_S)
        common = ok & ok_p & ok_m
        pick = lambda x, mask: x[common[mask]]  # noqa: E731
        J = (pick(plus, ok_p) - pick(minus, ok_m)) / (2 * OFFSET_STEP_S)
        res = pick(r, ok)
        sigma2 = float(np.sum(res**2) / (res.size - 1))
        inflation = float(np.mean(identify([res], float(np.median(np.diff(self.t1)))).inflation))
        return float(np.sqrt(sigma2 * inflation / np.sum(J**2)))
