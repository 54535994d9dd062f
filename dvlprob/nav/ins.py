"""NED strapdown mechanization at the IMU rate (Groves 2013, sec. 5.4), vectorised per window.

IMU sample k is the mean rate over (t[k-1], t[k]]. Between two epochs (DVL/GT times) earth
rate, gravity and the radii of curvature are held at their window-start values (over 1 s an AUV
moves ~1e-7 rad in latitude), and the slowly varying navigation-frame rotation
``w_in^n = w_ie^n + w_en^n`` is accumulated as one rotation vector, which makes every update
in the window a closed form or a cumulative sum/product:

    C_b^n(t_k) = Exp(-sum_j w_in^n_j dt_j) C_b^n(t_0) prod_{j<=k} Exp(w_ib^b_j dt_j)  (attitude)
    dv^n/dt    = C_b^n f_ib^b + g^n - (2 w_ie^n + w_en^n) x v^n                   (velocity)
    d(lat, lon, h)/dt from v^n (Groves 2013, eq. 5.45), trapezoidal rule            (position)

The velocity ODE is integrated exactly for a piecewise-constant forcing (its homogeneous part is
a rotation), with the specific force resolved at each sample's mid-interval attitude.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dvlprob import earth, memo
from dvlprob.data.trajectory import GroundTruth, IMUData
from dvlprob.rotations import euler_to_dcm, rotate, rotvec_to_dcm


@dataclass
class NavState:
    """INS solution at one instant: time [s], (lat, lon, h), v^n [m/s], C_b^n."""

    t: float
    pos: np.ndarray
    v: np.ndarray
    C: np.ndarray

    @classmethod
    def from_ground_truth(cls, gt: GroundTruth, i: int) -> "NavState":
        return cls(float(gt.t[i]), np.array([gt.lat[i], gt.lon[i], gt.alt[i]]), gt.v_ned[i].copy(),
                   euler_to_dcm(gt.euler[i]))


@dataclass
class Window:
    """INS output at the K step ends of one window: t (K,), the step lengths dt (K,), pos (K, 3),
    v (K, 3), the mean specific force in NED over each step f_n (K, 3) (the EKF's F uses it), and the attitude
    in factored form, ``C_b^n(t_k) = Exp(-nav[k]) C0 body[k]`` (see ``attitude``)."""

    t: np.ndarray
    dt: np.ndarray
    pos: np.ndarray
    v: np.ndarray
    f_n: np.ndarray
    C0: np.ndarray
    body: np.ndarray
    nav: np.ndarray

    def attitude(self, k: np.ndarray | int) -> np.ndarray:
        """C_b^n at step ends k: ``(3, 3)`` for an int, ``(len(k), 3, 3)`` for an index array."""
        return rotvec_to_dcm(-self.nav[k]) @ self.C0 @ self.body[k]

    def state(self, k: int = -1) -> NavState:
        return NavState(float(self.t[k]), self.pos[k].copy(), self.v[k].copy(), self.attitude(k))

    def until(self, k: int) -> "Window":
        """The window's first k + 1 steps: what mechanizing to t[k] alone gives (every step
        depends only on those before it)."""
        s = slice(0, k + 1)
        return Window(t=self.t[s], dt=self.dt[s], pos=self.pos[s], v=self.v[s], f_n=self.f_n[s], C0=self.C0,
                      body=self.body[s], nav=self.nav[s])

    def body_velocity(self, k: int) -> np.ndarray:
        """v^b = C_b^n^T v^n at step end k, (3,) [m/s]."""
        return self.attitude(k).T @ self.v[k]

    def body_acceleration(self, k: int, half_span: float) -> np.ndarray:
        """dv^b/dt at step end k: the body velocity's difference from the last step end at least
        ``half_span`` before t[k] (or the first) to the first at least ``half_span`` after it (or
        the last), over the time between, (3,) [m/s^2]. Centred on t[k], it does not lag the
        acceleration, as a difference that ends at t[k] does by half its span."""
        i = max(0, int(np.searchsorted(self.t, self.t[k] - half_span, side="right")) - 1)
        j = min(int(np.searchsorted(self.t, self.t[k] + half_span, side="left")), len(self.t) - 1)
        return (self.body_velocity(j) - self.body_velocity(i)) / (self.t[j] - self.t[i])


def cumulative_matmul(M: np.ndarray) -> np.ndarray:
    """Inclusive scan ``P_k = M_1 M_2 ... M_k`` in log2(K) batched products. ``(K, n, n)``."""
    P = M.copy()
    d = 1
    while d < len(P):
        P[d:] = P[:-d] @ P[d:]
        d *= 2
    return P


def mechanize(state: NavState, t: np.ndarray, acc: np.ndarray, gyro: np.ndarray) -> Window:
    """Propagate ``state`` through IMU steps ending at times t (K,), with corrected mean specific
    force ``acc`` and angular rate ``gyro`` (K, 3) over each step."""
    dt = np.empty((len(t), 1))
    dt[0, 0], dt[1:, 0] = t[0] - state.t, t[1:] - t[:-1]
    lat, h = state.pos[0], state.pos[2]
    g = earth.gravity_ned(lat, h)
    w_ie = earth.earth_rate_ned(lat)

    half = rotvec_to_dcm(0.5 * gyro * dt)  # Exp(dtheta / 2); Exp(dtheta) is its square
    body = cumulative_matmul(half @ half)
    body_mid = np.concatenate([half[:1], body[:-1] @ half[1:]])
    # specific force resolved in the window-start navigation frame, at each step's mid attitude
    f0 = (body_mid @ acc[:, :, None])[:, :, 0] @ state.C.T
    # Transport rate along the window from a velocity predictor that ignores the (1e-4 rad)
    # navigation-frame rotation; it rotates with heading in turns, so it is not held constant.
    a_pred = f0 + g
    w_en = earth.transport_rate_ned(lat, h, state.v + np.cumsum(a_pred * dt, axis=0) - 0.5 * a_pred * dt)

    def rotation_angles(rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Accumulated rotation vectors at the step ends and mid-steps of a slowly varying rate."""
        end = np.cumsum(rate * dt, axis=0)
        return end, end - 0.5 * rate * dt

    nav_end, nav_mid = rotation_angles(w_ie + w_en)
    f_n = rotate(-nav_mid, f0)

    # v(t) = E(t) v0 + E(t) sum_j E(t_mid_j)^T a_j dt_j with E = exp(-[w_cor x] t): the exact
    # solution of dv/dt = a - w_cor x v for forcing a held over each step.
    cor_end, cor_mid = rotation_angles(2.0 * w_ie + w_en)
    v = rotate(-cor_end, state.v + np.cumsum(rotate(cor_mid, f_n + g) * dt, axis=0))

    rate = earth.position_rate(lat, h, np.concatenate([state.v[None], v]))
    pos = state.pos + np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt, axis=0)
    return Window(t=t, dt=dt[:, 0], pos=pos, v=v, f_n=f_n, C0=state.C, body=body, nav=nav_end)


def window_steps(imu_t: np.ndarray, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """The IMU steps of one window (t0, t1]: their ends, the IMU sample times inside it and t1
    itself (K,), and the IMU sample of each step (K,). A sample that straddles t1 is split there;
    both parts take that sample's mean rate."""
    lo, hi = np.searchsorted(imu_t, t0, side="right"), np.searchsorted(imu_t, t1, side="left")
    return np.append(imu_t[lo:hi], t1), np.arange(lo, hi + 1)


def first_epoch(imu: IMUData, gt: GroundTruth) -> int:
    """Index of the first GT epoch that the IMU covers (sample 0 covers one interval before t[0])."""
    covered = imu.t[0] - np.median(np.diff(imu.t[:100]))
    idx = np.flatnonzero(gt.t >= covered)
    if idx.size == 0:
        raise ValueError(f"IMU data (from t = {imu.t[0]} s) starts after the last GT epoch ({gt.t[-1]} s)")
    return int(idx[0])


#: Bytes of pure-INS runs a process keeps (``dead_reckon``): a 400 s trajectory's is 40 kB.
REMEMBERED_BYTES = 16 * 2**20
dead_reckonings = memo.Remembered(REMEMBERED_BYTES)


def dead_reckon(imu: IMUData, gt: GroundTruth) -> tuple[np.ndarray, list[NavState]]:
    """Pure INS from GT at the first covered epoch; returns the GT indices and the INS state there.
    Made once per process for the same IMU and GT (``dvlprob.memo``): every job's data checks and
    scores need it."""
    return dead_reckonings.get((imu, gt), lambda: run_dead_reckoning(imu, gt))


def run_dead_reckoning(imu: IMUData, gt: GroundTruth) -> tuple[np.ndarray, list[NavState]]:
    """What ``dead_reckon`` computes, every time."""
    i0 = first_epoch(imu, gt)
    states = [NavState.from_ground_truth(gt, i0)]
    for t1 in gt.t[(gt.t > gt.t[i0]) & (gt.t <= imu.t[-1])]:
        t, sample = window_steps(imu.t, states[-1].t, t1)
        states.append(mechanize(states[-1], t, imu.acc[sample], imu.gyro[sample]).state())
    return np.arange(i0, i0 + len(states)), states
