"""DVL measurement models of the error-state EKF: each has ``h`` (the predicted measurement),
``H`` (its Jacobian with respect to the error state of ``x.layout``) and ``R``, the way filterpy's
EKF takes ``Hx`` and ``HJacobian``.

The DVL sits at lever arm l from the IMU (body frame) and its frame is turned from the body
frame by the configured mounting rotation C_b^d, less a small misalignment phi that the filter
may estimate; it measures the velocity of its own point in its frame, with a scale factor s,
at the epoch of the update (the DVL sample stamped t measures at t + d, and the filter updates
it at t + d0 + tau_hat: the epochs' own offset ``DVLData.epochs`` and the clock-offset state's
estimate so far, ``INSDVLFilter.run``):

    v_d = (1 + s) Exp(-[phi x]) u,     u = C_b^d (C_hat^T v_hat^n + w_ib^b x l)           (1)

w_ib^b and f_ib^b are the IMU's corrected rate and specific force at the epoch (``IMUSample``;
the earth-rate part of w is 7e-5 rad/s, 1e-4 m/s at 1.5 m). s, phi and tau are zero unless
``ekf.dvl_states`` estimates them. phi is a rotation vector: Exp(-[phi x]) = I - [phi x] only to
first order, and that model, at a mounting error of 1 deg per axis, leaves a velocity error of
|phi|^2 |u| / 2, 1 mm/s at 2 m/s, that a filter of a 1 mm/s DVL took for pitch misalignment (14.9
sigma off on a simulated mission; ``tests/test_dvl_states.py``). With the error conventions of
``dvlprob.nav.ekf`` (dx = estimate - truth, w_hat = w~ - b_hat_g, so w_hat - w = -db_g and
-db_g x l = l x db_g), E = Exp(-[phi x]), M = (1 + s) E C_b^d and J = J_l(-phi), SO(3)'s left
Jacobian (``dvlprob.rotations.left_jacobian``: dphi is the rotation vector's own error), to first
order in dx

    v_d_hat - v_d = M C_hat^T dv + M C_hat^T [v_hat x] psi + M [l x] db_g
                    + E u ds + (1 + s) [E u x] J dphi + (1 + s) E u' dtau                       (2)

with u' = C_b^d (f_ib^b + C_hat^T g^n - w_ib^b x v^b) the DVL frame's rate of change of the body
velocity (Coriolis, 1e-4 of it, and the lever arm's angular acceleration left out): an epoch
dtau too late sees the velocity u' dtau ahead. u' is the INS's own body acceleration over the
0.2 s centred on the epoch (``dvlprob.nav.ekf.ACCELERATION_SPAN_S``).

- ``VelocityUpdate``: z = v_d (3), the estimator's velocity (loosely coupled), H = eq. (2);
- ``BeamUpdate``: z_i = b_i^T v_d + beta_i for each received beam i (eq. (eqn:6) with eq.
  (eqn:7)'s bias, tightly coupled), H = rows of T times eq. (2), and 1 in beam i's bias column
  when the filter estimates beam biases; any number of beams from 1 to 4 is a (partial) update;
- ``MotionConstraint``: the vehicle's motion prior, z = 0 for its lateral and vertical body
  velocity (the non-holonomic constraint of land and underwater vehicles, e.g. Groves 2013,
  sec. 13.1.3), H = rows y, z of eq. (2) at the IMU; ``Constrained`` stacks it under a DVL model
  on pings whose beams leave part of the velocity unobserved (fewer than 3).

The constraint's error, the true body velocity, is correlated in time (a crab angle in a
current lasts tens of seconds), so a white-noise R of its variance sigma^2 per ping would make
the filter average it away as if independent. Its R per ping is instead the white-noise
equivalent of a first-order Gauss-Markov error of variance sigma^2 and correlation time tau,
``R = 2 sigma^2 tau / dt`` (the same spectral density at low frequency; Brown & Hwang 2012,
sec. 2.9), with sigma and tau from GT (``dvlprob calibrate``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import block_diag

from dvlprob.dvl import MIN_BEAMS, VELOCITY_RESOLUTION_MPS, velocity_at_dvl
from dvlprob.nav.states import FilterState, IMUSample
from dvlprob.rotations import left_jacobian, rotvec_to_dcm, skew


@dataclass(frozen=True)
class DVLMount:
    """Where the DVL is: lever arm l (3,) [m, body frame] and C_b^d (3, 3) (body to DVL frame);
    the configured one is ``dvlprob.build.dvl_mount``."""

    lever_arm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    C_bd: np.ndarray = field(default_factory=lambda: np.eye(3))

    def acceleration(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        """u' of eq. (2): the DVL frame's rate of change of the body velocity, (3,) [m/s^2]."""
        return self.C_bd @ imu.a

    def velocity(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        """Eq. (1): the DVL's velocity in its frame, (3,)."""
        u = velocity_at_dvl(x.nav.C.T @ x.nav.v, imu.w, self.lever_arm, self.C_bd)
        return (1.0 + x.dvl.scale) * (rotvec_to_dcm(-x.dvl.misalignment) @ u)

    def jacobian(self, x: FilterState, imu: IMUSample) -> dict[str, np.ndarray]:
        """Eq. (2) by block: d v_d / d dx, each (3, block size)."""
        nav, cal = x.nav, x.dvl
        turned = rotvec_to_dcm(-cal.misalignment)
        M = (1.0 + cal.scale) * (turned @ self.C_bd)
        u = velocity_at_dvl(nav.C.T @ nav.v, imu.w, self.lever_arm, self.C_bd)
        H_v = M @ nav.C.T
        blocks = {"v": H_v, "psi": H_v @ skew(nav.v), "b_g": M @ skew(self.lever_arm),
                  "scale_factor": (turned @ u)[:, None],
                  "misalignment": (1.0 + cal.scale) * skew(turned @ u) @ left_jacobian(-cal.misalignment)}
        if "time_offset" in x.layout:
            blocks["time_offset"] = (1.0 + cal.scale) * (turned @ self.acceleration(x, imu))[:, None]
        return blocks


@dataclass
class VelocityUpdate:
    """The estimator's DVL-frame velocity z (3,) with covariance R (3, 3), from ``beams`` beams."""

    z: np.ndarray
    R: np.ndarray
    mount: DVLMount
    beams: int = 4
    #: The least noise std of R [m/s] (``dvlprob.nav.update.floored_covariance``).
    R_floor_std = VELOCITY_RESOLUTION_MPS

    def usable(self) -> bool:
        return bool(np.isfinite(self.z).all())

    def h(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        return self.mount.velocity(x, imu)

    def H(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        return x.layout.matrix(3, self.mount.jacobian(x, imu))


@dataclass
class BeamUpdate:
    """The received beams z (k,), which beams they are ``index`` (k,), along the rows (k, 3) of
    T, with variances (k,)."""

    z: np.ndarray
    index: np.ndarray
    rows: np.ndarray
    variance: np.ndarray
    mount: DVLMount
    R_floor_std = VELOCITY_RESOLUTION_MPS

    @classmethod
    def received(cls, beams: np.ndarray, variance: np.ndarray, T: np.ndarray, mount: DVLMount) -> "BeamUpdate":
        """The update from one ping's beams (4,) and variances (4,), keeping the finite ones."""
        ok = np.isfinite(beams) & np.isfinite(variance)
        return cls(beams[ok], np.flatnonzero(ok), T[ok], variance[ok], mount)

    @property
    def beams(self) -> int:
        return len(self.z)

    @property
    def R(self) -> np.ndarray:
        return np.diag(self.variance)

    def usable(self) -> bool:
        return self.beams > 0

    def h(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        return self.rows @ self.mount.velocity(x, imu) + x.dvl.beam_bias[self.index]

    def H(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        parts = {k: self.rows @ J for k, J in self.mount.jacobian(x, imu).items()}
        parts["beam_bias"] = np.eye(4)[self.index]
        return x.layout.matrix(self.beams, parts)


@dataclass
class MotionConstraint:
    """z = 0 (2,) for the body velocity's lateral and vertical components at the IMU, with the
    white-noise-equivalent R = diag(2 sigma^2 tau / dt) (module docstring) over a ping interval
    dt; a part of ``Constrained``, not a measurement on its own."""

    R: np.ndarray
    z: np.ndarray = field(default_factory=lambda: np.zeros(2))
    AXES = slice(1, 3)  # body y, z

    @classmethod
    def from_statistics(cls, std_mps, time_s, dt: float) -> "MotionConstraint":
        """From the body velocity's std sigma (2,) [m/s] and correlation time tau (2,) [s]
        (``ekf.constraint_std_mps``, ``ekf.constraint_time_s``)."""
        return cls(np.diag(2.0 * np.square(std_mps) * np.asarray(time_s, dtype=float) / dt))

    def h(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        return (x.nav.C.T @ x.nav.v)[self.AXES]

    def H(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        """Eq. (2) at the IMU with no mounting, scale or misalignment: [C^T, C^T [v x]] rows y, z."""
        C_T = x.nav.C.T[self.AXES]
        return x.layout.matrix(2, {"v": C_T, "psi": C_T @ skew(x.nav.v)})


@dataclass
class Constrained:
    """A DVL model with the motion constraint below it (its z, h, H stacked, R block-diagonal);
    the DVL part is left out when it has nothing usable. ``beams`` counts the DVL's."""

    dvl: VelocityUpdate | BeamUpdate
    constraint: MotionConstraint
    R_floor_std = VELOCITY_RESOLUTION_MPS

    @property
    def parts(self) -> list:
        return [self.dvl, self.constraint] if self.dvl.usable() else [self.constraint]

    @property
    def beams(self) -> int:
        return self.dvl.beams if self.dvl.usable() else 0

    @property
    def z(self) -> np.ndarray:
        return np.concatenate([m.z for m in self.parts])

    @property
    def R(self) -> np.ndarray:
        return block_diag(*[m.R for m in self.parts])

    def usable(self) -> bool:
        return True

    def h(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        return np.concatenate([m.h(x, imu) for m in self.parts])

    def H(self, x: FilterState, imu: IMUSample) -> np.ndarray:
        return np.concatenate([m.H(x, imu) for m in self.parts])


#: What the filter takes from the DVL at one epoch.
DVLMeasurement = VelocityUpdate | BeamUpdate | Constrained


def constrain(measurements: list[DVLMeasurement], constraint: MotionConstraint) -> list[DVLMeasurement]:
    """The motion constraint below every DVL model with fewer than 3 usable beams."""
    return [Constrained(m, constraint) if not m.usable() or m.beams < MIN_BEAMS else m for m in measurements]


def velocity_updates(v: np.ndarray, R: np.ndarray, mount: DVLMount, beams: np.ndarray | None = None
                     ) -> list[VelocityUpdate]:
    """One velocity update per ping: v (E, 3), R (E, 3, 3); ``beams`` (E, 4), the pings' beams, are
    counted where finite (default: 4 where v is finite)."""
    counts = np.isfinite(beams).sum(1) if beams is not None else 4 * np.isfinite(v).all(1)
    return [VelocityUpdate(v[j], R[j], mount, int(counts[j])) for j in range(len(v))]


def beam_updates(beams: np.ndarray, variance: np.ndarray, T: np.ndarray, mount: DVLMount) -> list[BeamUpdate]:
    """One beam update per ping from the estimator's corrected beams (E, 4) and variances (E, 4)."""
    return [BeamUpdate.received(beams[j], variance[j], T, mount) for j in range(len(beams))]
