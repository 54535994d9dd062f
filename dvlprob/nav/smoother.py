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
"""

from __future__ import annotations

import numpy as np

from dvlprob import earth
from dvlprob.nav.results import EKFResult, Solution
from dvlprob.nav.ins import NavState
from dvlprob.nav.states import DVLCalibration, FilterState
from dvlprob.rotations import dcm_to_euler


def rts(P_post: np.ndarray, P_prior: np.ndarray, Phi: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The backward pass over E epochs: P_post = P_k|k, P_prior = P_k|k-1 (E, n, n), Phi_k from
    epoch k-1 to k (E, n, n) and the corrections dx_k fed back at each epoch (E, n). Returns the
    smoothed error about each epoch's corrected state (E, n) and its covariance (E, n, n)."""
    E, n = dx.shape
    dxs, Ps = np.zeros((E, n)), np.empty_like(P_post)
    Ps[-1] = P_post[-1]
    for k in range(E - 2, -1, -1):
        C = np.linalg.solve(P_prior[k + 1], Phi[k + 1] @ P_post[k]).T  # P_k|k Phi^T P_k+1|k^-1 (symmetric P)
        dxs[k] = C @ (dxs[k + 1] + dx[k + 1])
        Ps[k] = P_post[k] + C @ (Ps[k + 1] - P_prior[k + 1]) @ C.T
        Ps[k] = 0.5 * (Ps[k] + Ps[k].T)
    return dxs, Ps


def smooth(res: EKFResult) -> Solution:
    """The RTS-smoothed solution of a forward run, at its epochs, with the smoothed covariance."""
    dxs, Ps = rts(res.P, res.P_prior, res.Phi, res.dx)
    states = []
    for k in range(len(res.t)):
        x = FilterState(NavState(float(res.t[k]), res.pos[k].copy(), res.v_ned[k].copy(), res.C[k].copy()), res.layout,
                        np.concatenate([res.b_a[k], res.b_g[k]]),
                        DVLCalibration.from_vector(res.dvl[k]))
        x.correct(dxs[k])
        states.append(x)
    v = np.array([x.nav.v for x in states])
    pos = np.array([x.nav.pos for x in states]) if "p" in res.layout else integrate_position(res.start, res.t, v)
    C = np.array([x.nav.C for x in states])
    bias = np.array([x.imu_bias for x in states])
    return Solution(t=res.t, ping=res.ping, pos=pos, v_ned=v, euler=dcm_to_euler(C), C=C, b_a=bias[:, :3], b_g=bias[:, 3:],
                    dvl=np.array([x.dvl.vector() for x in states]), P=Ps)


def integrate_position(start: NavState, t: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
    """(lat, lon, h) at times t (E,) from ``start`` and the NED velocity there (E, 3), by the
    trapezoidal rule on eq. 5.45 of Groves 2013 (``earth.position_rate``). ``(E, 3)``."""
    pos, out = start.pos.copy(), []
    times, v = np.r_[start.t, t], np.vstack([start.v, v_ned])
    for k in range(1, len(times)):
        rate = earth.position_rate(pos[0], pos[2], v[k - 1:k + 1])
        pos = pos + 0.5 * (rate[0] + rate[1]) * (times[k] - times[k - 1])
        out.append(pos)
    return np.array(out)
