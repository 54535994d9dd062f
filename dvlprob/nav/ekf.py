"""Loosely coupled INS/DVL error-state EKF, paper section INS/DVL Fusion, eqs. (eqn:f)-(dz).

Error state (eq. (eqn:dx)), 12 x 1:  dx = [dv^n, psi^n, db_a, db_g].

Sign convention (Groves 2013, ch. 14): every error is *estimate minus truth*,
``dv = v_hat - v``, ``db = b_hat - b``, and the attitude error psi is defined by
``C_hat_b^n = (I + [psi x]) C_b^n``. The IMU is corrected as ``f_hat = f~ - b_hat_a``,
``w_hat = w~ - b_hat_g``. Then (eq. (eqn:f)) ``d(dx)/dt = F dx + G w`` with

    F = [ -[w_cor x]   -[f^n x]     -C_hat     0       ]     w_cor = 2 w_ie^n + w_en^n
        [  0           -[w_in x]     0        -C_hat   ]     w_in  = w_ie^n + w_en^n
        [  0            0            0         0       ]
        [  0            0            0         0       ]
    G = blockdiag(C_hat, C_hat, I, I),  w = [n_a, n_g, w_ba, w_bg] (white, spectral densities Q)

DVL update: a measurement model (``dvlprob.nav.measurements``: the DVL velocity, or the beams
one by one) gives the prediction ``z_hat = h(x)`` and, to first order, ``dz = z_hat - z = H dx - n_z``;
for the velocity of a DVL at the IMU with no mounting rotation

    H = [ C_hat^T,   C_hat^T [v_hat^n x],   0,   0 ]   (3 x 12)

so ``dx+ = K dz`` (eq. (dz)) estimates the error, and the closed-loop feedback subtracts it:
``v -= dv``, ``C_b^n = (I - [psi x]) C_hat_b^n``, ``b -= db``; dx is then reset to 0
(eq. (eqn:apriorizero)). P is propagated by eq. (eqn:pred) with Phi from the power series
of F over each propagation interval and updated in Joseph form.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.stats import chi2

from dvlprob import earth
from dvlprob.config import EKFConfig
from dvlprob.data.akit import GAP_FACTOR
from dvlprob.data.trajectory import IMUData
from dvlprob.nav.ins import NavState, Window, mechanize, step_grid
from dvlprob.rotations import dcm_to_euler, rotvec_to_dcm, skew
from dvlprob.units import DEG_PER_HOUR, DEG_PER_SQRT_HOUR, UG

if TYPE_CHECKING:  # the measurement models use this module's state layout
    from dvlprob.nav.measurements import Measurement

N_STATES = 12
#: What happened to a measurement: used in full (a velocity, or 3-4 beams), used with 1-2 beams
#: (``partial``), used with no DVL beam (``constraint``: the motion constraint alone), nothing
#: usable (``nan``), an invalid R, rejected by the gate.
STATUSES = ("updated", "partial", "constraint", "nan", "bad_R", "gated")
#: Relative asymmetry above which a measurement covariance R is rejected.
SYMMETRY_TOLERANCE = 1e-9
V, PSI, BA, BG = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)


def system_matrix(C: np.ndarray, f_n: np.ndarray, w_in: np.ndarray, w_cor: np.ndarray) -> np.ndarray:
    """F of eq. (eqn:f) for a batch of operating points. ``(B, 3, 3), (B, 3)... -> (B, 12, 12)``."""
    F = np.zeros((len(C), N_STATES, N_STATES))
    F[:, V, V] = -skew(w_cor)
    F[:, V, PSI] = -skew(f_n)
    F[:, V, BA] = -C
    F[:, PSI, PSI] = -skew(w_in)
    F[:, PSI, BG] = -C
    return F


def transition(F: np.ndarray, Qc: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phi by the power series of F tau to third order, and the discrete Q_d = (Phi G Qc G^T +
    G Qc G^T Phi^T) tau / 2 (Groves 2013, eqs. 3.34, 3.46). Batched over B intervals tau (B,).

    G Qc G^T = Qc: G = blockdiag(C_hat, C_hat, I, I) is orthonormal per block and each block of
    the diagonal Qc is a multiple of I (``noise_densities``), so ``C (q I) C^T = q I``."""
    Ft = F * tau[:, None, None]
    Ft2 = Ft @ Ft
    Phi = np.eye(N_STATES) + Ft + Ft2 / 2.0 + Ft2 @ Ft / 6.0
    PhiQ = Phi * np.diag(Qc)  # Phi Qc for a diagonal Qc
    Qd = 0.5 * (PhiQ + np.swapaxes(PhiQ, 1, 2)) * tau[:, None, None]
    return Phi, Qd


def noise_densities(cfg: EKFConfig) -> np.ndarray:
    """Qc = diag(VRW^2, ARW^2, accel and gyro bias random-walk^2), 12 x 12, SI units."""
    sd = [cfg.accel_vrw_ug_rthz * UG, cfg.gyro_arw_dpsh * DEG_PER_SQRT_HOUR,
          cfg.accel_bias_rw_ug_rts * UG, cfg.gyro_bias_rw_dph_rts * DEG_PER_HOUR]
    return np.diag(np.repeat(np.square(sd), 3))


def initial_covariance(cfg: EKFConfig) -> np.ndarray:
    sd = np.concatenate([np.full(3, cfg.p0_velocity), np.deg2rad(cfg.p0_attitude_deg),
                         np.full(3, cfg.p0_accel_bias_ug * UG), np.full(3, cfg.p0_gyro_bias_dph * DEG_PER_HOUR)])
    return np.diag(sd**2)


@dataclass
class EKFResult:
    """The filter at each measurement epoch (after its update): t (E,), pos (E, 3), v_ned (E, 3),
    euler (E, 3) [rad], b_a (E, 3), b_g (E, 3), P (E, 12, 12), what happened to each
    measurement: ``status`` (E,) in ``STATUSES``, the beams it used ``beams`` (E,) (3 for a velocity
    update), its normalised innovation squared ``nis`` (E,), ``dz^T S^-1 dz`` (NaN where no
    innovation was formed) and the innovation's degrees of freedom ``dof`` (E,)."""

    t: np.ndarray
    pos: np.ndarray
    v_ned: np.ndarray
    euler: np.ndarray
    b_a: np.ndarray
    b_g: np.ndarray
    P: np.ndarray
    status: np.ndarray
    beams: np.ndarray
    nis: np.ndarray
    dof: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)


def valid_covariance(R: np.ndarray) -> bool:
    """Finite, symmetric and positive definite (Cholesky succeeds)."""
    if not np.isfinite(R).all() or np.abs(R - R.T).max() > SYMMETRY_TOLERANCE * np.abs(R).max():
        return False
    try:
        np.linalg.cholesky(R)
    except np.linalg.LinAlgError:
        return False
    return True


class INSDVLFilter:
    """Closed-loop INS/DVL EKF. ``run`` drives it through one trajectory."""

    def __init__(self, cfg: EKFConfig):
        self.cfg = cfg
        self.Qc = noise_densities(cfg)
        self.gate = {k: chi2.ppf(cfg.gate_probability, k) for k in range(1, 5)} if cfg.gate_probability else None

    def discretize(self, start: NavState, w: Window) -> tuple[np.ndarray, np.ndarray]:
        """Phi and Q_d over one INS window, in intervals of about ``covariance_interval_s``
        with F at each interval's mid attitude and mean specific force. ``(C, 12, 12) x 2``."""
        dt = w.dt
        n = max(1, int(round(self.cfg.covariance_interval_s * len(w.t) / (w.t[-1] - start.t))))
        ends = np.arange(n - 1, len(w.t) + n - 1, n)
        ends[-1] = len(w.t) - 1  # the last interval ends at the window's end
        starts = np.concatenate([[0], ends[:-1] + 1])
        tau = w.t[ends] - np.concatenate([[start.t], w.t[ends[:-1]]])
        mid = (starts + ends) // 2
        f_mean = np.add.reduceat(w.f_n * dt[:, None], starts) / tau[:, None]
        lat, h = start.pos[0], start.pos[2]
        w_ie = earth.earth_rate_ned(lat)
        w_en = earth.transport_rate_ned(lat, h, w.v[mid])
        F = system_matrix(w.attitude(mid), f_mean, w_ie + w_en, 2 * w_ie + w_en)
        return transition(F, self.Qc, tau)

    @staticmethod
    def propagate(P: np.ndarray, Phi: np.ndarray, Qd: np.ndarray) -> np.ndarray:
        """Eq. (eqn:pred), ``P = Phi P Phi^T + Q``, over successive intervals."""
        for Phi_k, Q_k in zip(Phi, Qd):
            P = Phi_k @ P @ Phi_k.T + Q_k
        return P

    def update(self, x: NavState, P: np.ndarray, b: np.ndarray, m: Measurement, w_ib: np.ndarray
               ) -> tuple[np.ndarray, str, float]:
        """Eqs. (gain), (postriori) in Joseph form, (dz) for the measurement model m at the IMU's
        corrected rate w_ib (3,), and the closed-loop feedback into ``x`` and the accumulated IMU
        biases ``b`` (6,). Returns the new P, the status and the normalised innovation squared
        (NaN when no innovation was formed)."""
        if not m.usable():
            return P, "nan", np.nan
        R = m.R
        if not valid_covariance(R):
            return P, "bad_R", np.nan
        H = m.H(x)
        dz = m.h(x, w_ib) - m.z
        S = H @ P @ H.T + R
        nis = float(dz @ np.linalg.solve(S, dz))
        if self.gate is not None and nis > self.gate[len(dz)]:
            return P, "gated", nis
        K = np.linalg.solve(S, H @ P).T
        dx = K @ dz
        I_KH = np.eye(N_STATES) - K @ H
        P = I_KH @ P @ I_KH.T + K @ R @ K.T
        x.v -= dx[V]
        x.C = rotvec_to_dcm(-dx[PSI]) @ x.C  # (I - [psi x]) C_hat, kept a rotation
        b -= dx[6:]
        return 0.5 * (P + P.T), ("updated" if m.beams >= 3 else "partial" if m.beams else "constraint"), nis

    def run(self, imu: IMUData, start: NavState, t_meas: np.ndarray, measurements: list[Measurement]) -> EKFResult:
        """Filter from ``start`` through one measurement model per epoch at times t_meas (E,),
        which must lie after ``start.t`` and inside the IMU's coverage (others are dropped)."""
        check_imu(imu)
        grid = step_grid(imu.t, start.t, t_meas)
        t_meas = t_meas[grid.keep]
        measurements = [m for m, keep in zip(measurements, grid.keep) if keep]
        x, P, b = start, initial_covariance(self.cfg), np.zeros(6)
        out = {k: [] for k in ("pos", "v_ned", "C", "b", "P", "status", "beams", "nis", "dof")}
        lo = 0
        for j, hi in enumerate(grid.epoch_step):
            s, idx = slice(lo, hi + 1), grid.sample[lo:hi + 1]
            w = mechanize(x, grid.t[s], imu.acc[idx] - b[:3], imu.gyro[idx] - b[3:])
            P = self.propagate(P, *self.discretize(x, w))
            x = w.state()
            m = measurements[j]
            P, status, nis = self.update(x, P, b, m, imu.gyro[idx[-1]] - b[3:])
            used = m.beams if status in ("updated", "partial") else 0
            for key, val in (("pos", x.pos), ("v_ned", x.v), ("C", x.C), ("b", b.copy()), ("P", P), ("status", status),
                             ("beams", used), ("nis", nis), ("dof", len(m.z))):
                out[key].append(val)
            lo = hi + 1
        status = np.array(out["status"])
        bias = np.array(out["b"])
        return EKFResult(t=t_meas, pos=np.array(out["pos"]), v_ned=np.array(out["v_ned"]),
                         euler=dcm_to_euler(np.array(out["C"])), b_a=bias[:, :3], b_g=bias[:, 3:],
                         P=np.array(out["P"]), status=status, beams=np.array(out["beams"]),
                         nis=np.array(out["nis"]), dof=np.array(out["dof"]),
                         counts={**{s: int((status == s).sum()) for s in STATUSES},
                                 "beams_used": int(np.sum(out["beams"]))})


def check_imu(imu: IMUData) -> None:
    """The filter needs finite IMU samples without gaps; raise a ValueError naming the time."""
    bad = ~np.isfinite(np.column_stack([imu.t, imu.acc, imu.gyro])).all(axis=1)
    if bad.any():
        raise ValueError(f"IMU sample at t = {imu.t[np.flatnonzero(bad)[0]]} s is not finite")
    dt = np.diff(imu.t)
    gap = np.flatnonzero(dt > GAP_FACTOR * np.median(dt))
    if gap.size:
        raise ValueError(f"IMU gap of {dt[gap[0]]:.4g} s after t = {imu.t[gap[0]]} s ({gap.size} gaps)")
