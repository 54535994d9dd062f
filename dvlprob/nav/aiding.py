"""Aiding measurements of the error-state EKF besides the DVL, as every real INS/DVL system has
them, with ``h``, ``H`` and ``R`` like the DVL models (``dvlprob.nav.measurements``):

- ``DepthMeasurement``: a pressure sensor's depth d = -h [m]; ``dz = d_hat - d = dp_D - n``, so
  H is 1 in the down position error column.
- ``PositionFix``: a USBL (or surface GNSS) fix of the horizontal position. z = 0 and h is the
  estimate's north and east offset from the fix [m], so ``dz = [dp_N, dp_E] - n`` and H is the
  identity on the horizontal position error columns.

Each was taken at its own time t on the vehicle's clock, and updates at a DVL epoch (``INSDVLFilter.run``:
the ping's stamp plus the DVL clock offset estimated so far, so up to a ping interval plus that
offset later). h takes the position back over the lag ``L = t_epoch - t`` with the INS velocity,
``p(t) = p(t_epoch) - v L``, and H gains ``-L`` in the velocity error columns. The acceleration's
``a L^2 / 2`` is left out: over L = 0.7 s on a simulated mission, up to 0.046 m in depth where a
depth change starts or stops and 0.09 m horizontally in a turn (``tests/test_ekf.py``). Without
the lag a depth taken 0.7 s before its epoch read up to 0.27 m off against a 0.05 m sensor, which
the filter took for pitch and roll misalignment.

Both need the position error states (``StateLayout`` adds them with any aiding). Without a depth
sensor, a bias common to the four beams is indistinguishable from vertical velocity; without
position fixes, a scale factor on a straight leg at constant speed looks like an initial
velocity error. ``simulate`` makes them from GT with white noise on a seeded stream; ``recorded``
takes a log's own (a mission without GT).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dvlprob.data.trajectory import GroundTruth, Trajectory
from dvlprob.earth import geodetic_offset, ned_displacement
from dvlprob.nav.states import FilterState, IMUSample


@dataclass(frozen=True)
class AidingSensors:
    """Which aiding sensors a filter has (``depth``, ``position_fix``) and their noise: the depth
    sensor's std [m], a fix's std per horizontal axis [m] where it reports none, and the interval
    of simulated fixes [s] (the ``ekf`` group's ``aiding``, ``depth_std_m``, ``fix_std_m``,
    ``fix_interval_s``)."""

    sensors: tuple[str, ...] = ()
    depth_std_m: float = 0.05
    fix_std_m: float = 2.0
    fix_interval_s: float = 10.0


#: The least noise std of an aiding sensor's R [m] (``dvlprob.nav.update.floored_covariance``): a
#: millimetre for a depth, far below any pressure sensor's noise (the simulated aiding's is
#: 0.05 m, ``ekf.depth_std_m``); a centimetre for a position fix, an RTK GNSS fix's noise, the best
#: a fix has (a USBL's is metres).
DEPTH_FLOOR_STD_M, FIX_FLOOR_STD_M = 0.001, 0.01


@dataclass
class DepthMeasurement:
    """Depth z (1,) [m] with variance R (1, 1), taken at time t [s]."""

    z: np.ndarray
    R: np.ndarray
    t: float
    name = "depth"
    beams = 0
    R_floor_std = DEPTH_FLOOR_STD_M

    def usable(self) -> bool:
        return bool(np.isfinite(self.z).all())

    def h(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        return np.array([-x.nav.pos[2] - x.nav.v[2] * (x.nav.t - self.t)])

    def H(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        lag = x.nav.t - self.t
        return x.layout.matrix(1, {"p": np.array([[0.0, 0.0, 1.0]]), "v": np.array([[0.0, 0.0, -lag]])})


@dataclass
class PositionFix:
    """A horizontal position fix at (lat, lon) [rad] with R (2, 2) [m^2] on north and east, taken
    at time t [s]."""

    lat: float
    lon: float
    R: np.ndarray
    t: float
    name = "position_fix"
    beams = 0
    R_floor_std = FIX_FLOOR_STD_M

    @property
    def z(self) -> np.ndarray:
        return np.zeros(2)

    def usable(self) -> bool:
        return bool(np.isfinite([self.lat, self.lon]).all())

    def h(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        pos = x.nav.pos
        return ned_displacement(self.lat, self.lon, pos[2], pos[0], pos[1], pos[2])[:2] - x.nav.v[:2] * (x.nav.t - self.t)

    def H(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        return x.layout.matrix(2, {"p": np.eye(3)[:2], "v": -(x.nav.t - self.t) * np.eye(3)[:2]})


def simulate(gt: GroundTruth, sensors: AidingSensors, rng: np.random.Generator) -> list[list]:
    """The aiding of ``sensors.sensors`` at the times of ``gt`` (GT when each DVL ping measures, E): a
    depth at each, a position fix at the first of each ``fix_interval_s`` from the first, both GT
    plus white noise (``depth_std_m``, ``fix_std_m`` per axis), taken at GT's times. One list of
    measurements per ping."""
    t = gt.t
    depth_noise = sensors.depth_std_m * rng.standard_normal(len(t))
    fix_noise = sensors.fix_std_m * rng.standard_normal((len(t), 2))
    slot = np.floor((t - t[0]) / sensors.fix_interval_s) if "position_fix" in sensors.sensors else np.zeros(len(t))
    new_slot = np.r_[True, np.diff(slot) > 0]
    out: list[list] = []
    for j in range(len(t)):
        aids: list = []
        if "depth" in sensors.sensors:
            aids.append(DepthMeasurement(np.array([-gt.alt[j] + depth_noise[j]]), np.array([[sensors.depth_std_m**2]]),
                                         float(t[j])))
        if "position_fix" in sensors.sensors and new_slot[j]:
            pos = np.array([gt.lat[j], gt.lon[j], gt.alt[j]])
            lat, lon, _ = pos + geodetic_offset(pos, np.r_[fix_noise[j], 0.0])
            aids.append(PositionFix(lat, lon, sensors.fix_std_m**2 * np.eye(2), float(t[j])))
        out.append(aids)
    return out


def recorded(traj: Trajectory, sensors: AidingSensors) -> list:
    """The aiding of ``sensors.sensors`` from a log's own sensors, each sample at its own time: every
    depth (std ``depth_std_m``) and every position fix (R from the fix's reported std, else
    ``fix_std_m``). A DVL epoch updates with the newest depth and every fix since the DVL sample
    before it (``dvlprob.nav.navigator``), as a vehicle's navigator would have them."""
    out: list = []
    if "depth" in sensors.sensors and traj.depth is not None:
        d = traj.depth
        out += [DepthMeasurement(np.array([d.depth[k]]), np.array([[sensors.depth_std_m**2]]), float(d.t[k]))
                for k in range(len(d.t))]
    if "position_fix" in sensors.sensors and traj.fixes is not None:
        f = traj.fixes
        for k in range(len(f.t)):
            std = f.std[k] if np.isfinite(f.std[k]) else sensors.fix_std_m
            out.append(PositionFix(float(f.lat[k]), float(f.lon[k]), std**2 * np.eye(2), float(f.t[k])))
    return out
