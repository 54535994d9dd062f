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

The filter has filterpy's step form: ``predict(imu, epoch)`` mechanizes the nominal state to the
epoch and propagates P, ``update(m)`` applies one measurement model; ``step`` is one DVL epoch
(predict, the DVL update, the aiding updates) and ``run`` a loop of steps over a trajectory's
arrays. The navigator (``dvlprob.nav.navigator``) drives the same steps one sample at a time.
"""

from __future__ import annotations

import copy
import logging
from typing import Protocol

import numpy as np
from scipy.special import chdtri

from dvlprob import earth
from dvlprob.core import GAP_FACTOR
from dvlprob.data.trajectory import IMUData
from dvlprob.nav.ins import NavState, Window, mechanize, window_steps
from dvlprob.nav.results import EKFResult, Epoch
from dvlprob.nav.states import FilterState, IMUSample, StateLayout
from dvlprob.nav.update import floored_covariance, joseph_update
from dvlprob.rotations import skew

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

#: Seconds of DVL updates refused by the innovation gate in a row after which the filter fuses
#: them at the gate's bound (``INSDVLFilter.step``): PX4 EKF2's default limit of inertial dead
#: reckoning, ``EKF2_NOAID_TOUT`` = 5 s, after which it resets to its aiding. A gate that refuses a
#: DVL whose R is smaller than its disagreement with the INS (an estimator's overconfident R, a zero
#: one floored) would otherwise leave the INS alone for the rest of the mission: on A-KIT's T12 with
#: R of 1 mm/s, 397 of 398 pings gated and 1.8 km off.
GATE_TIMEOUT_S = 5.0
#: What an IMU gap leaves unknown (``INSDVLFilter.coast``): how the vehicle may have changed its
#: velocity and attitude while nothing measured them, as random walks of the vehicle's
#: acceleration and angular rate, white over ``COAST_CORRELATION_S``: the std added over a gap of
#: T seconds is ``rate * sqrt(COAST_CORRELATION_S * T)``. The rates are A-KIT's on its
#: manoeuvring missions 2, 3 and 10: GT's acceleration at the 99th percentile (0.31-0.37 m/s^2)
#: and the gyro's RMS rate (3.3-3.8 deg/s). A worst-case growth (16 deg/s, linear in T) made P's
#: attitude so wide that the first updates after a 30 s gap moved the velocity by 11 m/s.
COAST_ACCEL_MPS2 = 0.3
COAST_RATE_RPS = float(np.deg2rad(3.0))
COAST_CORRELATION_S = 1.0

log = logging.getLogger(__name__)


class Measurement(Protocol):
    """A measurement model (``dvlprob.nav.measurements``, ``dvlprob.nav.aiding``): z, R, the
    prediction h and its Jacobian H with respect to the error state of ``x.layout`` (given the
    corrected IMU at the epoch), the beams it carries (0 for an aiding sensor) and whether it
    holds anything usable."""

    z: np.ndarray
    R: np.ndarray
    beams: int
    #: The least noise std the measurement's kind has (its units), the floor of R.
    R_floor_std: float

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


class INSDVLFilter:
    """Closed-loop INS/DVL EKF over the error state ``layout``, with P propagated in intervals of
    about ``covariance_interval_s`` and the chi-square innovation gate of ``gate_probability``
    (None: off). Its state is the nominal ``x`` (``FilterState``) and ``P``; ``start`` sets them,
    ``predict`` and ``update`` step them (filterpy's shape), ``step`` is one DVL epoch and ``run``
    drives it through one trajectory."""

    def __init__(self, layout: StateLayout, covariance_interval_s: float, gate_probability: float | None):
        self.layout = layout
        self.Qc = layout.Qc
        self.covariance_interval_s = covariance_interval_s
        # chi-square quantiles by the inverse survival function (scipy.stats costs 1 s to import)
        self.gate = {k: chdtri(k, 1.0 - gate_probability) for k in range(1, 5)} if gate_probability else None
        self.x: FilterState | None = None
        self.P: np.ndarray | None = None
        #: The last ``predict``'s window transition, P before the updates, and the IMU at the
        #: epoch (the gyro sample, and the body acceleration with a clock-offset state).
        self.Phi: np.ndarray | None = None
        self.P_prior: np.ndarray | None = None
        self.epoch_imu: tuple[np.ndarray, np.ndarray | None] | None = None
        #: Measurements whose R was floored (``floored_covariance``); DVL updates fused at the
        #: gate's bound (``step``), and since when [s] the gate has refused the DVL (None: it has not).
        self.floored = 0
        self.softened = 0
        self.gated_since: float | None = None
        #: Across an IMU gap (``coast``): the transition since the last epoch that the next
        #: epoch's Phi takes in (None: no gap since the last ``predict``).
        self.Phi_carried: np.ndarray | None = None

    @property
    def with_offset(self) -> bool:
        """Whether the layout has the clock-offset state, the only one whose H reads the body
        acceleration (and so the IMU past the epoch)."""
        return "time_offset" in self.layout

    def start(self, state: NavState) -> None:
        """x at ``state`` with no bias or DVL calibration estimate, P = P0."""
        self.x, self.P = FilterState(copy.deepcopy(state), self.layout), self.layout.P0
        self.floored = self.softened = 0
        self.gated_since = self.Phi_carried = None

    def state_dict(self) -> dict:
        """x, P and the last predict's products (a copy): what ``load_state_dict`` resumes from."""
        return copy.deepcopy({k: getattr(self, k) for k in STEP_STATE})

    def load_state_dict(self, state: dict) -> None:
        for k in STEP_STATE:
            setattr(self, k, copy.deepcopy(state[k]))

    def epoch(self, t_meas: float) -> float:
        """When a measurement stamped ``t_meas`` updates: with a clock-offset state at
        ``t_meas + tau_hat``, the offset estimated so far (its nominal value enters through the
        epoch, as Li & Mourikis 2014 process a camera frame at its estimated time), not by
        extrapolating the velocity over tau_hat."""
        return float(t_meas) + self.x.dvl.time_offset

    def imu_needed(self, epoch: float) -> float:
        """The IMU time [s] ``predict`` to ``epoch`` reads up to: the epoch, and with a
        clock-offset state ``ACCELERATION_SPAN_S / 2`` past it."""
        return epoch + ACCELERATION_SPAN_S / 2 if self.with_offset else epoch

    def discretize(self, start: NavState, w: Window) -> tuple[np.ndarray, np.ndarray]:
        """Phi and Q_d over one INS window, in intervals of about ``covariance_interval_s``
        with F at each interval's mid attitude and mean specific force. ``(C, n, n) x 2``."""
        dt = w.dt
        n = max(1, int(round(self.covariance_interval_s * len(w.t) / (w.t[-1] - start.t))))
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

    def predict(self, imu: IMUData, epoch: float) -> None:
        """Mechanize x from its time to ``epoch`` through the IMU steps of ``imu`` between them
        (``window_steps``; the samples after x's time, up to the one that straddles the epoch,
        and with a clock-offset state on to ``imu_needed(epoch)`` or the IMU's end, for the body
        acceleration centred on the epoch) and propagate P by eq. (eqn:pred); keeps the window's
        Phi, P before the updates and the IMU at the epoch for ``update``."""
        x = self.x
        t, sample = window_steps(imu.t, x.nav.t, epoch)
        k = len(t) - 1  # the epoch's step
        if self.with_offset and epoch < imu.t[-1]:  # on past the epoch, for its centred acceleration
            t_on, sample_on = window_steps(imu.t, epoch, min(self.imu_needed(epoch), imu.t[-1]))
            t, sample = np.concatenate([t, t_on]), np.concatenate([sample, sample_on])
        b = x.imu_bias
        run_on = mechanize(x.nav, t, imu.acc[sample] - b[:3], imu.gyro[sample] - b[3:])
        w = run_on.until(k)
        self.P, self.Phi = self.propagate(self.P, *self.discretize(x.nav, w))
        if self.Phi_carried is not None:  # an IMU gap since the last epoch (``coast``)
            self.Phi, self.Phi_carried = self.Phi @ self.Phi_carried, None
        x.nav, self.P_prior = w.state(), self.P
        a_body = run_on.body_acceleration(k, ACCELERATION_SPAN_S / 2) if self.with_offset else None
        self.epoch_imu = (imu.gyro[sample[k]], a_body)

    def update(self, m: Measurement, soften: bool = False) -> tuple[str, float, np.ndarray | None]:
        """Eqs. (gain), (postriori) in Joseph form, (dz) for the measurement model m given the
        corrected IMU at the epoch, and the closed-loop feedback into x; R floored where it is
        zero or singular (``floored_covariance``). A measurement beyond the innovation gate is
        refused, or with ``soften`` fused with R scaled by NIS / gate (its innovation at the gate's
        bound, ``softened``). Returns the status, the normalised innovation squared (NaN when no
        innovation was formed) and the correction dx fed back (None when there was none)."""
        if not m.usable():
            return "nan", np.nan, None
        R, floored = floored_covariance(m.R, m.R_floor_std)
        if R is None:
            return "bad_R", np.nan, None
        if floored:
            if not self.floored:
                log.warning("a measurement's R (%s) has an eigenvalue below its floor, a noise std of %g: floored there "
                            "(a zero R, e.g. dvl.noise_std=0, would make the filter refuse or trust it exactly); "
                            "counted as floored_R", type(m).__name__, m.R_floor_std)
            self.floored += 1
        x, P = self.x, self.P
        imu = x.corrected(*self.epoch_imu)
        H = m.H(x, imu)
        dz = m.h(x, imu) - m.z
        nis = float(dz @ np.linalg.solve(H @ P @ H.T + R, dz))
        if self.gate is not None and nis > self.gate[len(dz)]:
            if not soften:
                return "gated", nis, None
            R = R * (nis / self.gate[len(dz)])
            self.softened += 1
        self.P, dx = joseph_update(P, H, R, dz)
        x.correct(dx)
        return ("updated" if m.beams >= 3 else "partial" if m.beams else "constraint"), nis, dx

    def coast(self, imu: IMUData, t: float) -> None:
        """Carry x and P from x's time to t [s] across an IMU gap: mechanize through the IMU up
        to its last sample before the gap (``imu``), then hold the velocity and attitude and move
        the position with the velocity; P grows by the IMU's noise and the biases' and DVL states'
        random walks over the gap (``transition`` with position driven by velocity alone), and by
        the manoeuvre the gap hides, random walks of ``COAST_ACCEL_MPS2`` and ``COAST_RATE_RPS``
        in the velocity and the attitude. The next epoch's Phi takes in the
        transition (``Phi_carried``), so the smoother sees one transition per epoch."""
        x = self.x
        Phi_carried = np.eye(self.layout.n) if self.Phi_carried is None else self.Phi_carried
        if len(imu.t) and imu.t[-1] > x.nav.t:
            self.predict(imu, float(imu.t[-1]))
            Phi_carried = self.Phi
        t0 = x.nav.t
        F = np.zeros((1, self.layout.n, self.layout.n))
        if "p" in self.layout:
            F[0, self.layout["p"], self.layout["v"]] = np.eye(3)
        Phi, Qd = transition(F, self.Qc, np.array([t - t0]))
        Q = Qd[0]
        for name, rate in (("v", COAST_ACCEL_MPS2), ("psi", COAST_RATE_RPS)):
            i = self.layout[name]
            Q[i, i] += rate**2 * COAST_CORRELATION_S * (t - t0) * np.eye(3)
        P = Phi[0] @ self.P @ Phi[0].T + Q
        self.P = 0.5 * (P + P.T)
        self.Phi_carried = Phi[0] @ Phi_carried
        x.nav.pos = x.nav.pos + earth.position_rate(x.nav.pos[0], x.nav.pos[2], x.nav.v) * (t - t0)
        x.nav.t = float(t)

    def coast_step(self, imu: IMUData, epoch: float, ping: int, m: Measurement, aiding: list[Measurement]) -> Epoch:
        """One DVL epoch inside an IMU gap: ``coast`` to it through ``imu``, the IMU before the gap,
        then the updates of ``step``; the IMU at the epoch is the last gyro sample, and no body
        acceleration (zero)."""
        self.coast(imu, epoch)
        self.Phi, self.Phi_carried, self.P_prior = self.Phi_carried, None, self.P
        gyro = self.epoch_imu[0] if self.epoch_imu is not None else np.zeros(3)
        self.epoch_imu = (gyro, np.zeros(3) if self.with_offset else None)
        return self.fuse(epoch, ping, m, aiding)

    def step(self, imu: IMUData, epoch: float, ping: int, m: Measurement, aiding: list[Measurement]) -> Epoch:
        """One DVL epoch: ``predict`` to it, then ``fuse`` its measurements. ``imu`` covers the
        epoch (``imu_needed``, or its end)."""
        self.predict(imu, epoch)
        return self.fuse(epoch, ping, m, aiding)

    def fuse(self, epoch: float, ping: int, m: Measurement, aiding: list[Measurement]) -> Epoch:
        """The updates of one DVL epoch, predicted to: ``update`` with the DVL model m, then with
        each aiding measurement. Once the gate has refused the DVL for ``GATE_TIMEOUT_S``, its
        updates are fused at the gate's bound (``update``'s ``soften``) until one passes the gate."""
        floored, softened = self.floored, self.softened
        timed_out = self.gated_since is not None and epoch - self.gated_since >= GATE_TIMEOUT_S
        status, nis, dx = self.update(m, soften=timed_out)
        if status == "gated" and self.gated_since is None:
            self.gated_since = epoch
        elif dx is not None and self.softened == softened:  # passed the gate: the streak is over
            self.gated_since = None
        dx_total = np.zeros(self.layout.n) if dx is None else dx
        applied = []
        for aid in aiding:
            _, _, dx = self.update(aid)
            if dx is not None:
                dx_total = dx_total + dx
                applied.append(aid.name)
        x = self.x
        return Epoch(t=epoch, ping=ping, pos=x.nav.pos, v_ned=x.nav.v, C=x.nav.C, b=x.imu_bias.copy(), dvl=x.dvl.vector(),
                     P=self.P, status=status, beams=m.beams if status in ("updated", "partial") else 0, nis=nis,
                     dof=len(m.z), P_prior=self.P_prior, Phi=self.Phi, dx=dx_total, aids=tuple(applied),
                     floored=self.floored - floored, softened=self.softened - softened)

    def run(self, imu: IMUData, start: NavState, t_meas: np.ndarray, measurements: list[Measurement],
            aiding: list[list[Measurement]] | None = None, end: float | None = None) -> EKFResult:
        """Filter from ``start`` through one DVL measurement model per epoch at times t_meas (E,),
        each followed by that epoch's aiding measurements (``aiding[j]``, default none): a loop of
        ``step``. Epochs (``epoch``) that do not lie after the previous one and inside the IMU's
        coverage, up to ``end`` when given, are dropped (``EKFResult.ping`` keeps the index of
        each one kept)."""
        check_imu(imu)
        aiding = aiding if aiding is not None else [[]] * len(t_meas)
        t_end = imu.t[-1] if end is None else min(end, imu.t[-1])
        self.start(start)
        epochs = []
        for j, (t_j, m) in enumerate(zip(t_meas, measurements)):
            epoch = self.epoch(t_j)
            if self.x.nav.t < epoch <= t_end:
                epochs.append(self.step(imu, epoch, j, m, aiding[j]))
        return EKFResult.of(epochs, self.layout, start)


#: What ``INSDVLFilter.state_dict`` holds.
STEP_STATE = ("x", "P", "Phi", "P_prior", "epoch_imu", "floored", "softened", "gated_since", "Phi_carried")


def check_imu(imu: IMUData) -> None:
    """The filter needs finite IMU samples without gaps; raise a ValueError naming the time."""
    bad = ~np.isfinite(np.column_stack([imu.t, imu.acc, imu.gyro])).all(axis=1)
    if bad.any():
        raise ValueError(f"IMU sample at t = {imu.t[np.flatnonzero(bad)[0]]} s is not finite")
    dt = np.diff(imu.t)
    gap = np.flatnonzero(dt > GAP_FACTOR * np.median(dt))
    if gap.size:
        raise ValueError(f"IMU gap of {dt[gap[0]]:.4g} s after t = {imu.t[gap[0]]} s ({gap.size} gaps)")
