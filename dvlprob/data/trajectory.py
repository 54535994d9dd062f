"""Typed containers for one trajectory: time in s, angles in rad, NED navigation frame."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import Enum

import numpy as np

from dvlprob.dvl import velocity_at_dvl
from dvlprob.earth import geodetic_offset, ned_displacement
from dvlprob.rotations import cross, dcm_to_euler, euler_to_dcm, log_so3, rotvec_to_dcm


class VelocityTruth(str, Enum):
    """Which velocity is the regression target and the reference for velocity RMSE."""

    dvl = "dvl"  # the recorded DVL velocity (the paper's training pairs (beams, v^DVL))
    gt = "gt"  # GT velocity rotated into the body frame, C_n^b v^n
    # self-supervised: beams and test reference as ``dvl``; the training labels are the RTS-smoothed
    # velocity of the self-calibrating filter on each training trajectory (``dvlprob.labels``)
    smoothed = "smoothed"


@dataclass(frozen=True)
class IMUData:
    """100 Hz strapdown IMU; sample k is the mean over (t[k-1], t[k]]. Shapes (N,), (N, 3)."""

    t: np.ndarray
    acc: np.ndarray  # specific force f_ib^b [m/s^2]
    gyro: np.ndarray  # angular rate w_ib^b [rad/s]
    #: The IMU's own attitude (roll, pitch, yaw [rad], body FRD in NED) where it reports one (a
    #: log's ``sensor_msgs/Imu`` orientation), else None: the start of a mission without GT.
    euler: np.ndarray | None = None


@dataclass(frozen=True)
class GroundTruth:
    """Reference navigation solution at its epochs (those of the DVL file). Shapes (M,), (M, 3)."""

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray  # altitude h [m], negative underwater
    v_ned: np.ndarray
    euler: np.ndarray  # roll, pitch, yaw [rad]

    @property
    def v_body(self) -> np.ndarray:
        """GT velocity in the body frame, ``C_n^b v^n``, (M, 3)."""
        return np.einsum("mji,mj->mi", euler_to_dcm(self.euler), self.v_ned)

    def body_rate(self) -> np.ndarray:
        """Body rate w_nb^b at the epochs (M, 3) [rad/s] from consecutive attitudes: central
        differences ``log(C_{k-1}^T C_{k+1}) / (t_{k+1} - t_{k-1})``, one-sided at the ends."""
        C = euler_to_dcm(self.euler)
        lo = np.concatenate([[0], np.arange(len(C) - 2), [len(C) - 2]])
        hi = np.concatenate([[1], np.arange(2, len(C)), [len(C) - 1]])
        return log_so3(np.swapaxes(C[lo], -1, -2) @ C[hi]) / (self.t[hi] - self.t[lo])[:, None]

    def at_point(self, r: np.ndarray) -> "GroundTruth":
        """GT of the point r (3,) [m, body frame] from GT's own reference point: position
        ``p + C_b^n r``, velocity ``v^n + C_b^n (w x r)`` (w the body rate, ``body_rate``), the same
        attitude. GT and the IMU refer to different points of a vehicle; every comparison needs
        one point (``data.gt_lever_arm_m``)."""
        r = np.asarray(r, dtype=float)
        if not r.any():
            return self
        C = euler_to_dcm(self.euler)
        pos = np.column_stack([self.lat, self.lon, self.alt])
        pos = pos + geodetic_offset(pos, C @ r)
        v = self.v_ned + np.einsum("eij,ej->ei", C, cross(self.body_rate(), r))
        return GroundTruth(t=self.t, lat=pos[:, 0], lon=pos[:, 1], alt=pos[:, 2], v_ned=v, euler=self.euler)

    def track_fit(self) -> tuple[float, float]:
        """How GT's horizontal velocity must be scaled and turned to agree with GT's own positions:
        one complex factor ``(1 + s) exp(i psi)`` on ``v_N + i v_E``, the least-squares fit of the
        position rate over each interval, ``(p_k+1 - p_k) / dt`` (north, east), to the mean of the
        velocities at its ends. Returns s [-] and psi [rad] (positive: the velocity turned from
        north towards east)."""
        d = ned_displacement(self.lat[0], self.lon[0], self.alt[0], self.lat, self.lon, self.alt)
        rate = np.diff(d[:, :2], axis=0) / np.diff(self.t)[:, None]
        v = 0.5 * (self.v_ned[1:, :2] + self.v_ned[:-1, :2])
        z_rate, z_v = rate[:, 0] + 1j * rate[:, 1], v[:, 0] + 1j * v[:, 1]
        k = np.vdot(z_v, z_rate) / np.vdot(z_v, z_v)
        return float(abs(k) - 1.0), float(np.angle(k))

    def velocity_turned(self, scale: float, angle: float) -> "GroundTruth":
        """GT with its horizontal velocity times ``(1 + scale) exp(i angle)`` (``track_fit``'s
        factor), the vertical and everything else as they are."""
        z = (self.v_ned[:, 0] + 1j * self.v_ned[:, 1]) * (1.0 + scale) * np.exp(1j * angle)
        return dataclasses.replace(self, v_ned=np.column_stack([z.real, z.imag, self.v_ned[:, 2]]))

    def covers(self, t: np.ndarray) -> np.ndarray:
        """Which times t (E,) lie within the epochs' span, where ``at`` interpolates."""
        return (t >= self.t[0]) & (t <= self.t[-1])

    def at(self, t: np.ndarray) -> "GroundTruth":
        """GT at times t (E,) inside its span (``covers``): position and NED velocity linear in
        time, the attitude along the rotation between the two epochs around each t; at an epoch,
        its own values (bit for bit). ``(E,) -> GroundTruth`` of E epochs."""
        t = np.asarray(t, dtype=float)
        if not self.covers(t).all():
            raise ValueError(f"GT spans {self.t[0]:.3f}-{self.t[-1]:.3f} s; asked for {t.min():.3f}-{t.max():.3f} s")
        node = np.minimum(np.searchsorted(self.t, t), len(self.t) - 1)  # the first epoch at or after t
        on = self.t[node] == t
        k = np.clip(node - 1, 0, len(self.t) - 2)  # off an epoch, t lies in (t_k, t_k+1)
        w = (t - self.t[k]) / (self.t[k + 1] - self.t[k])

        def lerp(x: np.ndarray) -> np.ndarray:
            ww, at_node = (w, on) if x.ndim == 1 else (w[:, None], on[:, None])
            return np.where(at_node, x[node], x[k] + (x[k + 1] - x[k]) * ww)

        C = euler_to_dcm(self.euler)
        turned = C[k] @ rotvec_to_dcm(w[:, None] * log_so3(np.swapaxes(C[k], -1, -2) @ C[k + 1]))
        euler = np.where(on[:, None], self.euler[node], dcm_to_euler(turned))
        return GroundTruth(t=t, lat=lerp(self.lat), lon=lerp(self.lon), alt=lerp(self.alt), v_ned=lerp(self.v_ned),
                           euler=euler)

    def body_rate_at(self, t: np.ndarray) -> np.ndarray:
        """``body_rate`` at times t (E,) inside the span, linear between epochs. ``(E, 3)``."""
        rate = self.body_rate()
        return np.stack([np.interp(t, self.t, rate[:, i]) for i in range(3)], -1)


@dataclass(frozen=True)
class DVLData:
    """Recorded DVL velocity in the body (DVL) frame at its stamps t; the sample stamped t
    measures the velocity at ``t + time_offset`` (the DVL's own clock against GT and the IMU:
    ``data.dvl_time_offsets``, ``dvl.time_offset_s``). Shapes (M,), (M, 3)."""

    t: np.ndarray
    v: np.ndarray
    time_offset: float = 0.0
    #: The DVL's own beam velocities (M, 4) [m/s] where the log records them (NaN: an invalid
    #: beam, a missing beam), in the beam order of ``dvl.beam_unit_vectors``; else None.
    beams: np.ndarray | None = None
    #: What a vehicle's DVL reports of itself where its log has it (else None; NaN in a ping
    #: without): its velocity covariance (M, 3, 3) [(m/s)^2], figure of merit (M,) [m/s],
    #: altitude (M,) [m] and the time its velocity is valid at (M,) [s, the trajectory's clock].
    covariance: np.ndarray | None = None
    fom: np.ndarray | None = None
    altitude: np.ndarray | None = None
    t_validity: np.ndarray | None = None

    def subset(self, keep: np.ndarray, time_offset: float | None = None) -> "DVLData":
        """The samples ``keep`` (a mask or indices) of every array, at ``time_offset`` (default its own)."""
        arrays = {f: None if getattr(self, f) is None else getattr(self, f)[keep]
                  for f in ("t", "v", "beams", "covariance", "fom", "altitude", "t_validity")}
        return DVLData(**arrays, time_offset=self.time_offset if time_offset is None else float(time_offset))

    @property
    def epochs(self) -> np.ndarray:
        """When each sample measures: ``t + time_offset`` (M,) [s], the filter's update times."""
        return self.t + self.time_offset if self.time_offset else self.t


@dataclass(frozen=True)
class Depth:
    """A depth sensor's depth below the surface [m] at its stamps t [s]. Shapes (K,), (K,)."""

    t: np.ndarray
    depth: np.ndarray


@dataclass(frozen=True)
class PositionFixes:
    """Geodetic position fixes (USBL, GNSS at the surface) at their stamps t [s]: latitude and
    longitude [rad], altitude [m] and the horizontal std [m] (NaN: not reported). Shapes (K,)."""

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    std: np.ndarray


@dataclass(frozen=True)
class Recording:
    """Where a vehicle's log puts a mission (``dvlprob.data.logfolder``): the absolute time of its
    t = 0 [ns since the epoch], the geodetic origin of its local ENU frame (lat_deg, lon_deg,
    alt_m; None: not given) and the frames its messages name, the world's (a REP-105 ``odom``
    or ``map``) and the body's. A-KIT and the simulator have no absolute time: 0 ns."""

    start_ns: int = 0
    origin: tuple[float, float, float] | None = None
    world_frame: str = "odom"
    body_frame: str = "base_link"


def label_order(label: str | int) -> tuple[bool, int, str]:
    """A sort key for trajectory names (``Trajectory.label``, ``Trajectory.key``): numbers in their
    order, then names."""
    label = str(label)
    return (not label.isdigit(), int(label) if label.isdigit() else 0, label)


def mission_key(label: str | int) -> int | str:
    """What results call a mission named ``label``: an integer name stands for itself (A-KIT's and
    the simulator's trajectories, a log's mission named ``12``), any other name is itself. A
    mission's key is the same whatever number its log gave it on import."""
    label = str(label)
    return int(label) if label.isdigit() and str(int(label)) == label else label


@dataclass(frozen=True)
class Trajectory:
    """One trajectory's IMU, GT and DVL, and the stamps of the DVL samples its loader found
    impossible (faster than ``dvl.max_speed_mps``: NaN, missing pings). A vehicle's own log
    (``dvlprob.data.logfolder``) may hold no GT (None: a mission to navigate, not to score), and the
    vehicle's depth and position fixes; ``name`` is its mission's name there, ``recording`` its
    clock, ENU origin and frames."""

    number: int
    imu: IMUData | None  # None: a DVL-only log's mission, to check, not to navigate
    gt: GroundTruth | None
    dvl: DVLData
    invalid_dvl: tuple[float, ...] = ()
    depth: Depth | None = None
    fixes: PositionFixes | None = None
    name: str = ""
    recording: Recording = Recording()

    @property
    def label(self) -> str:
        """What the trajectory is called in results: its mission's name, else its number (A-KIT's
        and the simulator's numbers are their names)."""
        return self.name or str(self.number)

    @property
    def key(self) -> int | str:
        """The mission as results, caches and random streams name it (``mission_key`` of its
        ``label``): never its import number."""
        return mission_key(self.label)

    @property
    def gt_at_pings(self) -> GroundTruth:
        """GT when each DVL sample measures (``dvl.epochs``), ``(M,)`` epochs."""
        return self.gt.at(self.dvl.epochs)

    def velocity(self, truth: VelocityTruth) -> np.ndarray:
        """The velocity the beams are made from and the reference of per-ping scores
        (``data.truth``): GT in the body frame for ``gt`` (when each sample measures), else the
        recorded DVL velocity (``dvl``; ``smoothed``, which replaces it only as the training
        label). (M, 3) [m/s]."""
        return self.gt_at_pings.v_body if VelocityTruth(truth) is VelocityTruth.gt else self.dvl.v

    def gt_at_dvl(self, lever_arm, C_bd: np.ndarray) -> np.ndarray:
        """What a perfect DVL at ``lever_arm`` turned by ``C_bd`` would read at each sample:
        ``C_b^d (v^b + w x l)`` of GT when the sample measures (``dvlprob.dvl.velocity_at_dvl``),
        ``(M, 3)`` [m/s]."""
        epochs = self.dvl.epochs
        return velocity_at_dvl(self.gt.at(epochs).v_body, self.gt.body_rate_at(epochs), lever_arm, C_bd)

    def with_gt_at_imu(self, gt_lever_arm) -> "Trajectory":
        """The trajectory with GT moved from its reference point, ``gt_lever_arm`` (3,) [m] from the
        IMU in the body frame, to the IMU's (``GroundTruth.at_point``); without GT, as it is."""
        if self.gt is None:
            return self
        return dataclasses.replace(self, gt=self.gt.at_point(-np.asarray(gt_lever_arm, dtype=float)))

    def with_dvl_time_offset(self, offset: float) -> "Trajectory":
        """The trajectory with the DVL measuring at stamp + ``offset`` [s], less the samples whose
        time falls outside GT's span (where nothing pairs with them; without GT, the IMU's)."""
        t = self.dvl.t + offset
        keep = self.gt.covers(t) if self.gt is not None else (t >= self.imu.t[0]) & (t <= self.imu.t[-1])
        return dataclasses.replace(self, dvl=self.dvl.subset(keep, offset))
