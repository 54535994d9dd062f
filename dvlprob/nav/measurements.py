"""DVL measurement models of the error-state EKF: each has ``h`` (the predicted measurement),
``H`` (its Jacobian with respect to the 12 error states) and ``R``, the way filterpy's EKF takes
``Hx`` and ``HJacobian``.

The DVL sits at lever arm l from the IMU (body frame) and its frame is turned from the body
frame by the mounting rotation C_b^d; it measures the velocity of its own point in its frame,

    v_d = C_b^d (C_hat^T v_hat^n + w_ib^b x l)                                        (1)

(w_ib^b is the IMU's corrected rate; its earth-rate part is 7e-5 rad/s, 1e-4 m/s at 1.5 m).
With the error conventions of ``dvlprob.nav.ekf`` (dx = estimate - truth, w_hat = w~ - b_hat_g,
so w_hat - w = -db_g and -db_g x l = l x db_g), to first order

    v_d_hat - v_d = C_b^d C_hat^T dv + C_b^d C_hat^T [v_hat x] psi + C_b^d [l x] db_g    (2)

- ``VelocityUpdate``: z = v_d (3), the estimator's velocity (loosely coupled), H = eq. (2);
- ``BeamUpdate``: z_i = b_i^T v_d for each received beam i (eq. (eqn:6), tightly coupled),
  H = rows of T times eq. (2); any number of beams from 1 to 4 is a (partial) update.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dvlprob.dvl import mounting_dcm, velocity_at_dvl
from dvlprob.nav.ekf import BG, N_STATES, PSI, V
from dvlprob.nav.ins import NavState
from dvlprob.rotations import skew


@dataclass(frozen=True)
class DVLMount:
    """Where the DVL is: lever arm l (3,) [m, body frame] and C_b^d (3, 3) (body to DVL frame)."""

    lever_arm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    C_bd: np.ndarray = field(default_factory=lambda: np.eye(3))

    @classmethod
    def from_config(cls, lever_arm_m, mounting_deg) -> "DVLMount":
        """From ``dvl.lever_arm_m`` and ``dvl.mounting_deg`` (roll, pitch, yaw of the DVL frame in
        the body frame)."""
        return cls(np.asarray(lever_arm_m, dtype=float), mounting_dcm(mounting_deg))

    def velocity(self, x: NavState, w_ib: np.ndarray) -> np.ndarray:
        """Eq. (1): the DVL's velocity in its frame, (3,)."""
        return velocity_at_dvl(x.C.T @ x.v, w_ib, self.lever_arm, self.C_bd)

    def jacobian(self, x: NavState) -> np.ndarray:
        """Eq. (2): d v_d / d dx, (3, 12)."""
        H = np.zeros((3, N_STATES))
        H[:, V] = self.C_bd @ x.C.T
        H[:, PSI] = H[:, V] @ skew(x.v)
        H[:, BG] = self.C_bd @ skew(self.lever_arm)
        return H


@dataclass
class VelocityUpdate:
    """The estimator's DVL-frame velocity z (3,) with covariance R (3, 3), from ``beams`` beams."""

    z: np.ndarray
    R: np.ndarray
    mount: DVLMount
    beams: int = 4

    def usable(self) -> bool:
        return bool(np.isfinite(self.z).all())

    def h(self, x: NavState, w_ib: np.ndarray) -> np.ndarray:
        return self.mount.velocity(x, w_ib)

    def H(self, x: NavState) -> np.ndarray:
        return self.mount.jacobian(x)


@dataclass
class BeamUpdate:
    """The received beams z (k,) along the rows (k, 3) of T, with variances (k,)."""

    z: np.ndarray
    rows: np.ndarray
    variance: np.ndarray
    mount: DVLMount

    @classmethod
    def received(cls, beams: np.ndarray, variance: np.ndarray, T: np.ndarray, mount: DVLMount) -> "BeamUpdate":
        """The update from one ping's beams (4,) and variances (4,), keeping the finite ones."""
        ok = np.isfinite(beams) & np.isfinite(variance)
        return cls(beams[ok], T[ok], variance[ok], mount)

    @property
    def beams(self) -> int:
        return len(self.z)

    @property
    def R(self) -> np.ndarray:
        return np.diag(self.variance)

    def usable(self) -> bool:
        return self.beams > 0

    def h(self, x: NavState, w_ib: np.ndarray) -> np.ndarray:
        return self.rows @ self.mount.velocity(x, w_ib)

    def H(self, x: NavState) -> np.ndarray:
        return self.rows @ self.mount.jacobian(x)


Measurement = VelocityUpdate | BeamUpdate


def velocity_updates(v: np.ndarray, R: np.ndarray, mount: DVLMount, beams: np.ndarray | None = None
                     ) -> list[VelocityUpdate]:
    """One velocity update per ping: v (E, 3), R (E, 3, 3); ``beams`` (E, 4), the pings' beams, are
    counted where finite (default: 4 where v is finite)."""
    counts = np.isfinite(beams).sum(1) if beams is not None else 4 * np.isfinite(v).all(1)
    return [VelocityUpdate(v[j], R[j], mount, int(counts[j])) for j in range(len(v))]


def beam_updates(beams: np.ndarray, variance: np.ndarray, T: np.ndarray, mount: DVLMount) -> list[BeamUpdate]:
    """One beam update per ping from the estimator's corrected beams (E, 4) and variances (E, 4)."""
    return [BeamUpdate.received(beams[j], variance[j], T, mount) for j in range(len(beams))]
