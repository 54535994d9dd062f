"""INS/DVL error-state EKF, paper section INS/DVL Fusion, eqs. (eqn:f)-(dz).

Error state (eq. (eqn:dx)), 12 x 1:  dx = [dv^n, psi^n, db_a, db_g], and optionally the position
and DVL error states; the layout is data (``dvlprob.nav.states.StateLayout``), so the filter
below never names a state by its index.

Sign convention (Groves 2013, ch. 14): every error is *estimate minus truth*,
``dv = v_hat - v``, ``db = b_hat - b``, and the attitude error psi is defined by
``C_hat_b^n = (I + [psi x]) C_b^n``. The IMU is corrected as ``f_hat = f~ - b_hat_a``,
``w_hat = w~ - b_hat_g``. Then (eq. (eqn:f)) ``d(dx)/dt = F dx + G w`` with

    F = [ -[w_cor x]   -[f^n x]     -C_hat     0       ]     w_cor = 2 w_ie^n + w_en^n
        [  0           -[w_in x]     0        -C_hat   ]     w_in  = w_ie^n + w_en^n
        [  0            0            0         0       ]
        [  0            0            0         0       ]
    G = blockdiag(C_hat, C_hat, I, I),  w = [n_a, n_g, w_ba, w_bg] (white, spectral densities Q)

and, when the layout has them, d(dp^n)/dt = dv^n (position in NED metres; the curvature terms,
~1e-7 of it, are left out) and d(dDVL)/dt = w_DVL (random walks).

DVL update: a measurement model (``dvlprob.nav.measurements``: the DVL velocity, or the beams
one by one) gives the prediction ``z_hat = h(x)`` and, to first order, ``dz = z_hat - z = H dx - n_z``;
for the velocity of a DVL at the IMU with no mounting rotation

    H = [ C_hat^T,   C_hat^T [v_hat^n x],   0,   0 ]   (3 x 12)

so ``dx+ = K dz`` (eq. (dz)) estimates the error, and the closed-loop feedback subtracts it
(``FilterState.correct``: ``v -= dv``, ``C_b^n = (I - [psi x]) C_hat_b^n``, ``b -= db``, ...);
dx is then reset to 0 (eq. (eqn:apriorizero)). P is propagated by eq. (eqn:pred) with Phi from
the power series of F over each propagation interval and updated in Joseph form. Aiding
measurements (depth, position fixes) update after the DVL at the same epoch. Each epoch keeps
what a fixed-interval smoother needs (``dvlprob.nav.smoother``): the window's Phi, P before and
after the update, the correction fed back, the corrected nominal state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.special import chdtri

from dvlprob import earth
from dvlprob.config import EKFConfig
from dvlprob.data.akit import GAP_FACTOR
from dvlprob.data.trajectory import IMUData
from dvlprob.nav.ins import NavState, Window, mechanize, window_steps
from dvlprob.nav.states import FilterState, IMUSample, StateLayout
from dvlprob.rotations import dcm_to_euler, skew

#: What happened to a measurement: used in full (a velocity, or 3-4 beams), used with 1-2 beams
#: (``partial``), used with no DVL beam (``constraint``: the motion constraint alone), nothing
#: usable (``nan``), an invalid R, rejected by the gate.
STATUSES = ("updated", "partial", "constraint", "nan", "bad_R", "gated")
#: Span [s] over which the INS's body acceleration at an epoch is taken (``IMUSample.a``,
#: ``Window.body_acceleration``): what the clock-offset state's H is made of. One 100 Hz
#: accelerometer sample carries 3e-3 m/s^2 of white noise (30 ug/sqrt(Hz)), not much less than a
#: speed change's 0.02-0.06 m/s^2, and H would count that noise as information about the offset
#: (on the simulator the offset then ends up to 5 sigma off); over 0.2 s it is 4.5x smaller. The
#: span is centred on the epoch: the INS runs 0.1 s past it for this alone (the filter runs on
#: logs; in real time a ping would wait 0.1 s). A span that ended at the epoch lagged the
#: acceleration by 0.1 s, which at a 1 mm/s DVL's noise left the offset overconfident (its NEES
#: 16.3 against 1 over 12 simulated missions, 3.1 centred; ``docs/navigation.md``). The body
#: velocity's difference keeps gravity and the turn's centripetal term consistent, which a mean
#: of the specific force does not. H takes every component as it is: setting those within 3 sigma
#: of the span's noise to 0 made a slow true acceleration near that level count on some epochs and
#: not on others, and at a 1 mm/s DVL's noise left the offset's NEES at 6.0 against 1 over 48
#: simulated missions (2.4 without it; at 0.02 m/s 1.07 and 1.00; ``docs/navigation.md``).
ACCELERATION_SPAN_S = 0.2
#: Relative asymmetry above which a measurement covariance R is rejected.
SYMMETRY_TOLERANCE = 1e-9


class Measurement(Protocol):
    """A measurement model (``dvlprob.nav.measurements``, ``dvlprob.nav.aiding``): z, R, the
    prediction h and its Jacobian H with respect to the error state of ``x.layout`` (given the
    corrected IMU at the epoch), the beams it carries (0 for an aiding sensor) and whether it
    holds anything usable."""

    z: np.ndarray
    R: np.ndarray
    beams: int

    def usable(self) -> bool: ...

    def h(self, x: FilterState, imu: IMUSample) -> np.ndarray: ...

    def H(self, x: FilterState, imu: IMUSample) -> np.ndarray: ...


def system_matrix(layout: StateLayout, C: np.ndarray, f_n: np.ndarray, w_in: np.ndarray, w_cor: np.ndarray
                  ) -> np.ndarray:
    """F of eq. (eqn:f) for a batch of operating points. ``(B, 3, 3), (B, 3)... -> (B, n, n)``."""
    V, PSI, BA, BG = (layout[k] for k in ("v", "psi", "b_a", "b_g"))
    F = np.zeros((len(C), layout.n, layout.n))
    F[:, V, V] = -skew(w_cor)
    F[:, V, PSI] = -skew(f_n)
    F[:, V, BA] = -C
    F[:, PSI, PSI] = -skew(w_in)
    F[:, PSI, BG] = -C
    if "p" in layout:
        F[:, layout["p"], V] = np.eye(3)
    return F


def transition(F: np.ndarray, Qc: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phi by the power series of F tau to third order, and the discrete Q_d = (Phi G Qc G^T +
    G Qc G^T Phi^T) tau / 2 (Groves 2013, eqs. 3.34, 3.46). Batched over B intervals tau (B,).

    G Qc G^T = Qc: G = blockdiag(C_hat, C_hat, I, ...) is orthonormal per block and each block of
    the diagonal Qc is a multiple of I (``StateLayout.Qc``), so ``C (q I) C^T = q I``."""
    Ft = F * tau[:, None, None]
    Ft2 = Ft @ Ft
    Phi = np.eye(F.shape[-1]) + Ft + Ft2 / 2.0 + Ft2 @ Ft / 6.0
    PhiQ = Phi * np.diag(Qc)  # Phi Qc for a diagonal Qc
    Qd = 0.5 * (PhiQ + np.swapaxes(PhiQ, 1, 2)) * tau[:, None, None]
    return Phi, Qd


def valid_covariance(R: np.ndarray) -> bool:
    """Finite, symmetric and positive definite (Cholesky succeeds)."""
    if not np.isfinite(R).all() or np.abs(R - R.T).max() > SYMMETRY_TOLERANCE * np.abs(R).max():
        return False
    try:
        np.linalg.cholesky(R)
    except np.linalg.LinAlgError:
        return False
    return True


def joseph_update(P: np.ndarray, H: np.ndarray, R: np.ndarray, dz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (gain), (postriori): ``K = P H^T S^-1``, ``dx = K dz``, P in Joseph form
    ``(I - K H) P (I - K H)^T + K R K^T``. Returns the new P (symmetrised) and dx."""
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T
    I_KH = np.eye(len(P)) - K @ H
    P = I_KH @ P @ I_KH.T + K @ R @ K.T
    return 0.5 * (P + P.T), K @ dz


@dataclass
class Solution:
    """A navigation solution at the measurement epochs: t (E,), which measurement each epoch
    updated with ``ping`` (E,) (its index in the filter's input, the DVL sample), pos (E, 3), v_ned (E, 3), euler
    (E, 3) [rad] and C (E, 3, 3), b_a (E, 3), b_g (E, 3), the DVL calibration estimates ``dvl``
    (E, 9) = [s, phi (3) [rad], beta (4) [m/s], tau [s]] (zero where not estimated) and P (E, n, n): the
    filter's (``EKFResult``) or the smoother's (``dvlprob.nav.smoother``)."""

    t: np.ndarray
    ping: np.ndarray
    pos: np.ndarray
    v_ned: np.ndarray
    euler: np.ndarray
    C: np.ndarray
    b_a: np.ndarray
    b_g: np.ndarray
    dvl: np.ndarray
    P: np.ndarray


@dataclass
class EKFResult(Solution):
    """The filter at each measurement epoch, after its updates (``Solution``), under ``layout``,
    and what happened to each DVL measurement: ``status`` (E,) in ``STATUSES``, the beams it used
    ``beams`` (E,) (3 for a velocity update), its normalised innovation squared ``nis`` (E,),
    ``dz^T S^-1 dz`` (NaN where no innovation was formed) and the innovation's degrees of
    freedom ``dof`` (E,); the aiding updates applied (``counts``: ``depth``, ``position_fix``).
    For the smoother: the start state, P before the epoch's updates ``P_prior`` (E, n, n), the
    window's transition ``Phi`` (E, n, n) (from the previous epoch, or the start) and the
    correction ``dx`` (E, n) fed back at the epoch."""

    status: np.ndarray
    beams: np.ndarray
    nis: np.ndarray
    dof: np.ndarray
    layout: StateLayout
    start: NavState
    P_prior: np.ndarray
    Phi: np.ndarray
    dx: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)


class INSDVLFilter:
    """Closed-loop INS/DVL EKF over the error state ``layout`` (default: from ``cfg``). ``run``
    drives it through one trajectory."""

    def __init__(self, cfg: EKFConfig, layout: StateLayout | None = None):
        self.cfg = cfg
        self.layout = layout if layout is not None else StateLayout.from_config(cfg)
        self.Qc = self.layout.Qc
        # chi-square quantiles by the inverse survival function (scipy.stats costs 1 s to import)
        self.gate = {k: chdtri(k, 1.0 - cfg.gate_probability) for k in range(1, 5)} if cfg.gate_probability else None

    def discretize(self, start: NavState, w: Window) -> tuple[np.ndarray, np.ndarray]:
        """Phi and Q_d over one INS window, in intervals of about ``covariance_interval_s``
        with F at each interval's mid attitude and mean specific force. ``(C, n, n) x 2``."""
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
        F = system_matrix(self.layout, w.attitude(mid), f_mean, w_ie + w_en, 2 * w_ie + w_en)
        return transition(F, self.Qc, tau)

    @staticmethod
    def propagate(P: np.ndarray, Phi: np.ndarray, Qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (eqn:pred), ``P = Phi P Phi^T + Q``, over successive intervals; also the product
        of their Phi (the window's transition)."""
        Phi_window = np.eye(len(P))
        for Phi_k, Q_k in zip(Phi, Qd):
            P = Phi_k @ P @ Phi_k.T + Q_k
            Phi_window = Phi_k @ Phi_window
        return P, Phi_window

    def update(self, x: FilterState, P: np.ndarray, m: Measurement, imu: IMUSample
               ) -> tuple[np.ndarray, str, float, np.ndarray | None]:
        """Eqs. (gain), (postriori) in Joseph form, (dz) for the measurement model m given the
        corrected IMU at the epoch, and the closed-loop feedback into ``x``. Returns the new P, the
        status, the normalised innovation squared (NaN when no innovation was formed) and the
        correction dx fed back (None when there was none)."""
        if not m.usable():
            return P, "nan", np.nan, None
        R = m.R
        if not valid_covariance(R):
            return P, "bad_R", np.nan, None
        H = m.H(x, imu)
        dz = m.h(x, imu) - m.z
        nis = float(dz @ np.linalg.solve(H @ P @ H.T + R, dz))
        if self.gate is not None and nis > self.gate[len(dz)]:
            return P, "gated", nis, None
        P, dx = joseph_update(P, H, R, dz)
        x.correct(dx)
        return P, ("updated" if m.beams >= 3 else "partial" if m.beams else "constraint"), nis, dx

    def run(self, imu: IMUData, start: NavState, t_meas: np.ndarray, measurements: list[Measurement],
            aiding: list[list[Measurement]] | None = None, end: float | None = None) -> EKFResult:
        """Filter from ``start`` through one DVL measurement model per epoch at times t_meas (E,),
        each followed by that epoch's aiding measurements (``aiding[j]``, default none). With a
        clock-offset state, measurement j updates at ``t_meas[j] + tau_hat``, the offset estimated
        so far (the state's nominal value enters through the epoch, as Li & Mourikis 2014 process
        a camera frame at its estimated time), not by extrapolating the velocity over tau_hat.
        Epochs that do not lie after the previous one and inside the IMU's coverage, up to ``end``
        when given, are dropped (``EKFResult.ping`` keeps the index of each one kept)."""
        check_imu(imu)
        aiding = aiding if aiding is not None else [[]] * len(t_meas)
        L = self.layout
        with_offset = "time_offset" in L  # the only state whose H reads the body acceleration
        t_end = imu.t[-1] if end is None else min(end, imu.t[-1])
        x, P = FilterState(start, L), L.P0
        keys = ("t", "ping", "pos", "v_ned", "C", "b", "dvl", "P", "status", "beams", "nis", "dof", "P_prior", "Phi", "dx")
        out: dict[str, list] = {k: [] for k in keys}
        aids: dict[str, int] = {}
        for j, (t_j, m) in enumerate(zip(t_meas, measurements)):
            epoch = float(t_j) + x.dvl.time_offset
            if not x.nav.t < epoch <= t_end:
                continue
            t, sample = window_steps(imu.t, x.nav.t, epoch)
            k = len(t) - 1  # the epoch's step
            if with_offset and epoch < imu.t[-1]:  # on past the epoch, for its centred acceleration
                t_on, sample_on = window_steps(imu.t, epoch, min(epoch + ACCELERATION_SPAN_S / 2, imu.t[-1]))
                t, sample = np.concatenate([t, t_on]), np.concatenate([sample, sample_on])
            b = x.imu_bias
            run_on = mechanize(x.nav, t, imu.acc[sample] - b[:3], imu.gyro[sample] - b[3:])
            w = run_on.until(k)
            P, Phi = self.propagate(P, *self.discretize(x.nav, w))
            x.nav, P_prior = w.state(), P
            last = sample[k]
            a_body = run_on.body_acceleration(k, ACCELERATION_SPAN_S / 2) if with_offset else None
            P, status, nis, dx = self.update(x, P, m, x.corrected(imu.gyro[last], a_body))
            dx_total = np.zeros(L.n) if dx is None else dx
            for aid in aiding[j]:
                P, _, _, dx = self.update(x, P, aid, x.corrected(imu.gyro[last], a_body))
                if dx is not None:
                    dx_total = dx_total + dx
                    aids[aid.name] = aids.get(aid.name, 0) + 1
            used = m.beams if status in ("updated", "partial") else 0
            for key, val in (("t", epoch), ("ping", j), ("pos", x.nav.pos), ("v_ned", x.nav.v), ("C", x.nav.C),
                             ("b", x.imu_bias.copy()), ("dvl", x.dvl.vector()), ("P", P), ("status", status),
                             ("beams", used), ("nis", nis), ("dof", len(m.z)), ("P_prior", P_prior), ("Phi", Phi),
                             ("dx", dx_total)):
                out[key].append(val)
        status = np.array(out["status"], dtype=str)
        bias, C = np.array(out["b"]).reshape(-1, 6), np.array(out["C"]).reshape(-1, 3, 3)
        arrays = {k: np.array(out[k]) for k in ("t", "ping", "pos", "v_ned", "dvl", "P", "beams", "nis", "dof",
                                                "P_prior", "Phi", "dx")}
        return EKFResult(**arrays, euler=dcm_to_euler(C), C=C, b_a=bias[:, :3], b_g=bias[:, 3:], status=status,
                         layout=L, start=start,
                         counts={**{s: int((status == s).sum()) for s in STATUSES},
                                 "beams_used": int(np.sum(out["beams"])), **aids})


def check_imu(imu: IMUData) -> None:
    """The filter needs finite IMU samples without gaps; raise a ValueError naming the time."""
    bad = ~np.isfinite(np.column_stack([imu.t, imu.acc, imu.gyro])).all(axis=1)
    if bad.any():
        raise ValueError(f"IMU sample at t = {imu.t[np.flatnonzero(bad)[0]]} s is not finite")
    dt = np.diff(imu.t)
    gap = np.flatnonzero(dt > GAP_FACTOR * np.median(dt))
    if gap.size:
        raise ValueError(f"IMU gap of {dt[gap[0]]:.4g} s after t = {imu.t[gap[0]]} s ({gap.size} gaps)")
