"""Fixed-interval Rauch-Tung-Striebel smoother after the closed-loop error-state EKF.

Post-processing, as every survey-grade INS package runs it (A-KIT's own GT is such a smoothed
INS/DVL solution). The forward filter keeps, at each epoch k, the transition Phi_k of the window
that ends there, P before (P_k|k-1) and after (P_k|k) the epoch's updates, the correction
dx_k it fed back and the corrected nominal state x_k (``EKFResult``). After the closed-loop
reset the filtered error is zero about x_k, and about the predicted nominal it is the
correction itself; so the RTS recursion (Rauch, Tung & Striebel 1965; Groves 2013, sec. 3.4.2)

    x^s_k = x_k|k + C_k (x^s_k+1 - x_k+1|k),   C_k = P_k|k Phi_k+1^T P_k+1|k^-1
    P^s_k = P_k|k + C_k (P^s_k+1 - P_k+1|k) C_k^T

becomes, for the smoothed error dx^s_k about x_k (estimate minus truth, dx^s_E = 0),

    dx^s_k = C_k (dx^s_k+1 + dx_k+1)

and the smoothed state is x_k corrected by dx^s_k (``FilterState.correct``). The reset's own
attitude Jacobian (I - [dpsi/2 x]) is left out, as in the forward filter: the corrections are
far below 1e-2 rad. Where position is not a state it is integrated again from the smoothed
velocity, from the start.

``smooth`` runs it over a whole mission at once; ``FixedLagSmoother`` over a window of the last
``nav.smoother_lag_s`` seconds, for a navigator whose mission has no end in memory.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np

from dvlprob import earth
from dvlprob.nav.results import EKFResult, Epoch, Solution
from dvlprob.nav.ins import NavState
from dvlprob.nav.states import DVLCalibration, FilterState, StateLayout
from dvlprob.rotations import dcm_to_euler


def rts_gain(P_post: np.ndarray, P_prior_next: np.ndarray, Phi_next: np.ndarray) -> np.ndarray:
    """The smoother gain of epoch k, ``C_k = P_k|k Phi_k+1^T P_k+1|k^-1`` (n, n) (P symmetric)."""
    return np.linalg.solve(P_prior_next, Phi_next @ P_post).T


def rts_step(C: np.ndarray, P_post: np.ndarray, dxs_next: np.ndarray, dx_next: np.ndarray, Ps_next: np.ndarray,
             P_prior_next: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One step back, epoch k from k+1: ``dx^s_k = C_k (dx^s_k+1 + dx_k+1)`` and
    ``P^s_k = P_k|k + C_k (P^s_k+1 - P_k+1|k) C_k^T`` (symmetrised)."""
    P = P_post + C @ (Ps_next - P_prior_next) @ C.T
    return C @ (dxs_next + dx_next), 0.5 * (P + P.T)


def rts(P_post: np.ndarray, P_prior: np.ndarray, Phi: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The backward pass over E epochs: P_post = P_k|k, P_prior = P_k|k-1 (E, n, n), Phi_k from
    epoch k-1 to k (E, n, n) and the corrections dx_k fed back at each epoch (E, n). Returns the
    smoothed error about each epoch's corrected state (E, n) and its covariance (E, n, n)."""
    E, n = dx.shape
    dxs, Ps = np.zeros((E, n)), np.empty_like(P_post)
    Ps[-1] = P_post[-1]
    for k in range(E - 2, -1, -1):
        C = rts_gain(P_post[k], P_prior[k + 1], Phi[k + 1])
        dxs[k], Ps[k] = rts_step(C, P_post[k], dxs[k + 1], dx[k + 1], Ps[k + 1], P_prior[k + 1])
    return dxs, Ps


def corrected(t: float, pos: np.ndarray, v_ned: np.ndarray, C: np.ndarray, b: np.ndarray, dvl: np.ndarray,
              layout: StateLayout, dx: np.ndarray) -> FilterState:
    """The nominal state at one epoch (position, NED velocity, C_b^n, IMU biases (6,), DVL
    calibration (9,)) corrected by the smoothed error dx (n,) about it."""
    x = FilterState(NavState(float(t), pos.copy(), v_ned.copy(), C.copy()), layout, b.copy(), DVLCalibration.from_vector(dvl))
    x.correct(dx)
    return x


def smooth(res: EKFResult) -> Solution:
    """The RTS-smoothed solution of a forward run, at its epochs, with the smoothed covariance."""
    dxs, Ps = rts(res.P, res.P_prior, res.Phi, res.dx)
    states = [corrected(res.t[k], res.pos[k], res.v_ned[k], res.C[k], np.concatenate([res.b_a[k], res.b_g[k]]),
                        res.dvl[k], res.layout, dxs[k]) for k in range(len(res.t))]
    v = np.array([x.nav.v for x in states])
    pos = np.array([x.nav.pos for x in states]) if "p" in res.layout else integrate_position(res.start, res.t, v)
    C = np.array([x.nav.C for x in states])
    bias = np.array([x.imu_bias for x in states])
    return Solution(t=res.t, ping=res.ping, pos=pos, v_ned=v, euler=dcm_to_euler(C), C=C, b_a=bias[:, :3], b_g=bias[:, 3:],
                    dvl=np.array([x.dvl.vector() for x in states]), P=Ps)


def position_step(pos: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
    """(lat, lon, h) after dt [s] from ``pos`` with the NED velocity v (2, 3) at both ends: the
    trapezoidal rule on eq. 5.45 of Groves 2013 (``earth.position_rate``)."""
    rate = earth.position_rate(pos[0], pos[2], v)
    return pos + 0.5 * (rate[0] + rate[1]) * dt


def integrate_position(start: NavState, t: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
    """(lat, lon, h) at times t (E,) from ``start`` and the NED velocity there (E, 3)
    (``position_step`` after step). ``(E, 3)``."""
    pos, out = start.pos.copy(), []
    times, v = np.r_[start.t, t], np.vstack([start.v, v_ned])
    for k in range(1, len(times)):
        pos = position_step(pos, v[k - 1:k + 1], times[k] - times[k - 1])
        out.append(pos)
    return np.array(out)


class FixedLagSmoother:
    """The smoother of a navigator that runs for hours: the RTS recursion above over the epochs
    of the last ``lag_s`` only. An epoch leaves the window, smoothed, when the newest epoch is
    more than ``lag_s`` after it: its estimate given every measurement up to that epoch
    (x^s_k|j, j the first epoch beyond the lag), the fixed-interval smoother's over the run so far.
    Its memory is the window's epochs, whatever the mission's length. Where position is not a state
    it is integrated from the smoothed velocity of the epochs it has let go, from ``start``.
    ``push`` and ``finish`` return the epochs that leave, as ``Epoch`` with the smoothed state and P."""

    def __init__(self, lag_s: float, layout: StateLayout, start: NavState):
        self.lag_s, self.layout = lag_s, layout
        self.window: deque[Epoch] = deque()
        self.gains: deque[np.ndarray] = deque()  # C_k of each epoch but the newest (``rts_gain``), made once
        self.last = (float(start.t), start.pos.copy(), start.v.copy())  # the previous epoch let go: t, pos, v

    def push(self, epoch: Epoch) -> list[Epoch]:
        """Take the filter's next epoch; return those it pushes out of the window, smoothed."""
        if self.window:
            self.gains.append(rts_gain(self.window[-1].P, epoch.P_prior, epoch.Phi))
        self.window.append(epoch)
        out = []
        while self.window[-1].t - self.window[0].t > self.lag_s:
            dxs, Ps = self.backward()
            out.append(self.let_go(self.window.popleft(), dxs[0], Ps[0]))
            self.gains.popleft()
        return out

    def finish(self) -> list[Epoch]:
        """The end of the mission: every epoch left in the window, smoothed by all of them."""
        if not self.window:
            return []
        dxs, Ps = self.backward()
        out = [self.let_go(e, dx, P) for e, dx, P in zip(list(self.window), dxs, Ps)]
        self.window.clear()
        self.gains.clear()
        return out

    def backward(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """``rts`` over the window with its gains: each epoch's smoothed error and covariance,
        oldest first."""
        w, C = self.window, self.gains
        dxs, Ps = [np.zeros(len(w[-1].dx))], [w[-1].P]  # newest first
        for k in range(len(w) - 2, -1, -1):
            dx, P = rts_step(C[k], w[k].P, dxs[-1], w[k + 1].dx, Ps[-1], w[k + 1].P_prior)
            dxs.append(dx)
            Ps.append(P)
        return dxs[::-1], Ps[::-1]

    def let_go(self, e: Epoch, dx: np.ndarray, P: np.ndarray) -> Epoch:
        x = corrected(e.t, e.pos, e.v_ned, e.C, e.b, e.dvl, self.layout, dx)
        pos = x.nav.pos
        if "p" not in self.layout:
            t0, pos0, v0 = self.last
            pos = position_step(pos0, np.vstack([v0, x.nav.v]), e.t - t0)
        self.last = (float(e.t), pos, x.nav.v)
        return dataclasses.replace(e, pos=pos, v_ned=x.nav.v, C=x.nav.C, b=x.imu_bias, dvl=x.dvl.vector(), P=P)

