"""DVL installation calibration from trajectories with GT: scale factor, mounting, lever arm and
each trajectory's DVL clock offset; the recorded DVL's own error in the filter's terms.

The DVL measures its own point's velocity in its frame (``dvlprob.dvl.velocity_at_dvl``),
``v_d = (1 + s) C_b^d (v^b + w x l)``, and its sample stamped t measures that velocity at t + d
(its clock runs d behind GT's and the IMU's; ``DVLData.time_offset``). With C_b^d = I - [delta x]
for a small mounting rotation delta and first order in (s, delta, l):

    v_d(t) - v^b(t + d) = s v^b + [v^b x] delta + [w x] l        (v^b, w at t + d)      (1)

linear in theta = (s, delta, l), 7 unknowns, 3 equations per GT epoch, with v^b = C_n^b v^n
and the body rate w from consecutive GT attitudes (the reference, not the rebuilt IMU), both
interpolated at t + d. Each trajectory has its own d (the DVL's clock is reset with its
logging): theta is the least-squares fit of (1) given the d, each d the minimiser of its
trajectory's residual given theta (a grid, then Brent's method), alternated to convergence.
Along track a wrong d reads as the acceleration times d, across track in a steady turn as
v omega d, which a lever arm along x mimics at one speed: speed changes tell them apart.

Outliers (a spike in the DVL file) are left out: an epoch with a residual beyond
``REJECT_SIGMA`` robust standard deviations (1.4826 MAD per axis, at least the DVL's resolution)
on any axis is rejected and the fit repeated until the set is stable; the rejected epochs are
reported. Standard errors come from the Gauss-Newton normal matrix of the joint fit (theta and
every d; d's column by central differences), ``sigma^2 f (J^T J)^-1`` with sigma^2 from the
residuals and f their AR(1) effective-sample factor (``dvlprob.calibration.ar1``, the mean over the axes):
the residuals are correlated in time, and a white-noise error would be too small by sqrt(f).

    python -m dvlprob calibrate data=akit [--json FILE]   (training trajectories of the data config)
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

from dvlprob.calibration.ar1 import identify
from dvlprob.dvl import VELOCITY_RESOLUTION_MPS
from dvlprob.files import array_digest, atomic_write, file_lock
from dvlprob.random_streams import mission_id
from dvlprob.data.trajectory import Trajectory, label_order, mission_key
from dvlprob.rotations import skew

PARAMETERS = ("scale", "mount_roll_deg", "mount_pitch_deg", "mount_yaw_deg", "lever_x_m", "lever_y_m", "lever_z_m")
#: theta's units in PARAMETERS order: angles in deg, the rest SI.
TO_REPORTED = np.r_[1.0, np.full(3, np.rad2deg(1.0)), np.ones(3)]
#: Where a DVL clock offset is searched [s]: A-KIT's lie in 0.5-1.5 s (PROVENANCE.md, "The DVL's
#: clock"); the range stays below the shortest period of the motion that could alias it (turns
#: and speed changes of tens of seconds). The coarse grid's step [s] and the tolerance of the
#: refinement [s].
OFFSET_RANGE_S = (-2.5, 2.5)
OFFSET_GRID_S = 0.1
OFFSET_TOLERANCE_S = 1e-4
#: Rejection threshold in robust standard deviations: a gross error, not a tail. The residuals of
#: (1) are heavy-tailed in fast turns (1 Hz GT interpolated): on A-KIT 5 robust std reject up to
#: 60% of a turning trajectory's epochs, 10 reject 1-3 epochs of 2, 3, 5, 6 and 10 and none of 12
#: and 13; a spike of 0.5 m/s on a residual scale of 0.011 m/s is 45 of them.
REJECT_SIGMA = 10.0
#: MAD to standard deviation for Gaussian data, and the least residual scale that rejection uses
#: [m/s]: a DVL's velocity resolution (a noise-free simulated DVL's residuals are interpolation
#: errors far below it).
MAD_TO_STD = 1.4826
MIN_SCALE_MPS = VELOCITY_RESOLUTION_MPS
#: Alternations of the fit before it must have converged, and the rejection passes.
MAX_ITERATIONS = 20
#: Central-difference step of the residual's derivative in d [s].
OFFSET_STEP_S = 0.01
#: Part of a cached calibration's key (``cached_calibration``): raised when ``calibrate`` fits
#: differently, so that a calibration cached by the older fit is made again.
CALIBRATION_VERSION = 2


def design(traj: Trajectory, offset: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (1) for one trajectory with its DVL at stamp + ``offset``: A (K, 3, 7), y (K, 3) over the
    K samples whose time GT covers (and that are not missing), and the indices of those samples (K,)."""
    t = traj.dvl.t + offset
    idx = np.flatnonzero(traj.gt.covers(t) & np.isfinite(traj.dvl.v).all(1))
    v_b, w = traj.gt.at(t[idx]).v_body, traj.gt.body_rate_at(t[idx])
    return np.concatenate([v_b[:, :, None], skew(v_b), skew(w)], axis=2), traj.dvl.v[idx] - v_b, idx


@dataclass
class Calibration:
    """theta (7,) in SI (PARAMETERS order, angles in rad) with its standard errors; per trajectory
    the DVL clock offset d [s] with its standard error and its correlation with lever_x, the
    epochs (DVL stamps [s]) rejected as outliers; the RMS of the DVL minus GT per axis [m/s]
    ``before`` eq. (1) (at the stamps, no installation) and ``after`` it (over the kept epochs);
    ``cov`` (7, 7) is theta's covariance (``se`` its diagonal's root)."""

    theta: np.ndarray
    se: np.ndarray
    cov: np.ndarray
    offsets: dict[int, float]
    offset_se: dict[int, float]
    offset_lever_x_corr: dict[int, float]
    rejected: dict[int, list[float]]
    rms_before: np.ndarray
    rms_after: np.ndarray
    rms_after_by_trajectory: dict[int, np.ndarray] = field(default_factory=dict)

    @property
    def lever_arm(self) -> np.ndarray:
        return self.theta[4:]

    @property
    def scale(self) -> float:
        return float(self.theta[0])

    @property
    def misalignment(self) -> np.ndarray:
        """delta (3,) [rad]: C_b^d = I - [delta x]."""
        return self.theta[1:4]

    def table(self) -> str:
        rows = [f"{'parameter':>16} {'estimate':>10} {'std err':>9}"]
        rows += [f"{p:>16} {x:10.4f} {e:9.4f}" for p, x, e in zip(PARAMETERS, self.theta * TO_REPORTED,
                                                                     self.se * TO_REPORTED)]
        rows.append(f"{'traj':>5} {'d [s]':>8} {'std [s]':>8} {'corr(d, lever_x)':>17} {'rejected':>8} "
                    f"{'RMS after x/y/z [m/s]':>22}")
        for n, d in self.offsets.items():
            rms = " ".join(f"{r:.4f}" for r in self.rms_after_by_trajectory.get(n, []))
            rows.append(f"{n:>5} {d:8.3f} {self.offset_se[n]:8.3f} {self.offset_lever_x_corr[n]:17.2f} "
                        f"{len(self.rejected[n]):8d} {rms:>22}")
        rows.append(f"residual RMS x/y/z [m/s]: before {' '.join(f'{r:.4f}' for r in self.rms_before)}, "
                    f"after {' '.join(f'{r:.4f}' for r in self.rms_after)}")
        return "\n".join(rows)

    def state(self) -> dict[str, Any]:
        """Every field as JSON (arrays as lists, mission keys as strings), which
        ``from_state`` reads back exactly."""
        def encode(x: Any) -> Any:
            if isinstance(x, dict):
                return {str(k): encode(v) for k, v in x.items()}
            return x.tolist() if isinstance(x, np.ndarray) else x
        return {f.name: encode(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> "Calibration":
        arrays = ("theta", "se", "cov", "rms_before", "rms_after")
        by_trajectory = lambda d, f: {mission_key(k): f(v) for k, v in d.items()}  # noqa: E731
        return cls(**{k: np.asarray(v) for k, v in state.items() if k in arrays},
                   **{k: by_trajectory(state[k], float) for k in ("offsets", "offset_se", "offset_lever_x_corr")},
                   rejected=by_trajectory(state["rejected"], list),
                   rms_after_by_trajectory=by_trajectory(state["rms_after_by_trajectory"], np.asarray))

    def as_json(self) -> dict[str, Any]:
        """Everything ``table`` prints: ``{"time_offset_s": {traj: {value, std, corr_lever_x}},
        "installation": {parameter: {value, std}}, "rejected_epochs": {traj: [t, ...]},
        "residual_rms": {"before": [x, y, z], "after": [...], "by_trajectory": {traj: [...]}}}``."""
        return {"time_offset_s": {str(n): {"value": d, "std": self.offset_se[n], "corr_lever_x": self.offset_lever_x_corr[n]}
                                  for n, d in self.offsets.items()},
                "installation": {p: {"value": float(x), "std": float(e)}
                                 for p, x, e in zip(PARAMETERS, self.theta * TO_REPORTED, self.se * TO_REPORTED)},
                "rejected_epochs": {str(n): r for n, r in self.rejected.items()},
                "residual_rms": {"before": self.rms_before.tolist(), "after": self.rms_after.tolist(),
                                 "by_trajectory": {str(n): r.tolist() for n, r in self.rms_after_by_trajectory.items()}}}


def residual(traj: Trajectory, theta: np.ndarray, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (1)'s residual ``y - A theta`` (K, 3) at the samples GT covers, and their indices."""
    A, y, idx = design(traj, offset)
    return y - A @ theta, idx


def fit_offset(traj: Trajectory, theta: np.ndarray, keep: np.ndarray | None = None, near: float | None = None) -> float:
    """The DVL clock offset d [s] that minimises the trajectory's mean squared residual of eq. (1)
    under ``theta`` over its samples ``keep`` (bool (M,), default all): the best point of a grid
    over ``OFFSET_RANGE_S``, or ``near`` an earlier estimate, then Brent's method between its
    neighbours."""
    keep = np.ones(len(traj.dvl.t), dtype=bool) if keep is None else keep

    def cost(d: float) -> float:
        r, idx = residual(traj, theta, d)
        ok = keep[idx]
        return float(np.mean(r[ok] ** 2)) if ok.any() else np.inf

    return minimise_offset(cost, near)


def profile_offset(traj: Trajectory) -> float:
    """The d [s] that minimises the trajectory's own residual with theta fitted at each d (the
    profile over theta): where the alternation starts. From theta fitted at the stamps instead,
    trajectory 13 of A-KIT alone ends at d = 1.00 s, a local minimum (RMS 7.5/6.8/6.5 mm/s; at its
    profile's d = 1.52 s, 4.8/5.8/2.5 mm/s)."""
    keep = {traj.key: np.ones(len(traj.dvl.t), dtype=bool)}

    def cost(d: float) -> float:
        r, _ = residual(traj, fit_theta([traj], {traj.key: d}, keep), d)
        return float(np.mean(r**2)) if len(r) else np.inf

    return minimise_offset(cost)


def minimise_offset(cost, near: float | None = None) -> float:
    """The clock offset [s] that minimises ``cost(d)``: the best point of a grid over
    ``OFFSET_RANGE_S``, or ``near`` an earlier estimate, then Brent's method between its
    neighbours."""
    if near is None:
        grid = np.arange(OFFSET_RANGE_S[0], OFFSET_RANGE_S[1] + OFFSET_GRID_S / 2, OFFSET_GRID_S)
        best = int(np.argmin([cost(d) for d in grid]))
        lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    else:
        lo, hi = near - OFFSET_GRID_S, near + OFFSET_GRID_S
    return float(minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": OFFSET_TOLERANCE_S}).x)


def within(r: np.ndarray, centre: np.ndarray | None = None, scale: np.ndarray | None = None) -> np.ndarray:
    """Which rows of residuals r (K, 3) lie within ``REJECT_SIGMA`` robust standard deviations of
    the centre on every axis (centre and scale: the median and 1.4826 MAD of r itself unless
    given, e.g. pooled over trajectories)."""
    centre = np.median(r, 0) if centre is None else centre
    scale = MAD_TO_STD * np.median(np.abs(r - centre), 0) if scale is None else scale
    return (np.abs(r - centre) <= REJECT_SIGMA * np.maximum(scale, MIN_SCALE_MPS)).all(1)


def calibrate(trajectories: list[Trajectory], time_offsets: bool = True) -> Calibration:
    """theta and each trajectory's d by eq. (1) over the given trajectories, outliers rejected
    (module docstring), alternated until the set of kept epochs repeats (epochs at the threshold
    may flip back and forth; the estimates then no longer move). ``time_offsets=False``: every d
    held at the trajectory's own ``dvl.time_offset``."""
    # one trajectory starts from its profile (``profile_offset``); several from their stamps, whose
    # common theta is fitted over trajectories of different offsets (from the profiles the A-KIT
    # fit of 1-11 ends 0.023 m (1 std) away in lever z and 0.05 s in trajectory 3's offset)
    alone = time_offsets and len(trajectories) == 1
    offsets = {t.key: profile_offset(t) if alone else float(t.dvl.time_offset) for t in trajectories}
    keep = {t.key: np.ones(len(t.dvl.t), dtype=bool) for t in trajectories}
    seen: set[bytes] = set()  # the kept sets so far: a set seen before ends the alternation
    for iteration in range(MAX_ITERATIONS):
        theta = fit_theta(trajectories, offsets, keep)
        if time_offsets:  # the grid once (theta from the profiles' offsets), then about the last estimate
            offsets = {t.key: fit_offset(t, theta, keep[t.key], None if iteration == 0 else offsets[t.key])
                       for t in trajectories}
        seen.add(np.concatenate([keep[n] for n in sorted(keep, key=label_order)]).tobytes())
        keep = inliers(trajectories, theta, offsets)
        if np.concatenate([keep[n] for n in sorted(keep, key=label_order)]).tobytes() in seen:
            break
    else:
        raise ValueError(f"calibrate: the fit did not converge in {MAX_ITERATIONS} alternations")
    theta = fit_theta(trajectories, offsets, keep)
    return summarise(trajectories, theta, offsets, keep, time_offsets)


def cached_calibration(cache_dir: str | None, trajectories: list[Trajectory], time_offsets: bool = True) -> Calibration:
    """``calibrate(trajectories, time_offsets)``, or the same read from ``cache_dir/calibration/``,
    keyed by what eq. (1) reads of the trajectories (their keys, DVL samples and clock offsets,
    GT) and ``time_offsets``: every job, command and check of the same data shares one
    calibration, made once."""
    if not cache_dir:
        return calibrate(trajectories, time_offsets)
    key = array_digest([np.array([CALIBRATION_VERSION, time_offsets])] + [
        a for t in trajectories for a in (np.array([mission_id(t.key), t.dvl.time_offset]), t.dvl.t, t.dvl.v, t.gt.t,
                                          t.gt.lat, t.gt.lon, t.gt.alt, t.gt.v_ned, t.gt.euler)])
    path = Path(cache_dir) / "calibration" / f"{key}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    with file_lock(path.with_suffix(".lock")):
        if path.is_file():
            return Calibration.from_state(json.loads(path.read_text()))
        cal = calibrate(trajectories, time_offsets)
        with atomic_write(path) as tmp:
            tmp.write_text(json.dumps(cal.state()))
    return cal


def fit_theta(trajectories: list[Trajectory], offsets: dict[int, float], keep: dict[int, np.ndarray]) -> np.ndarray:
    """Least squares of eq. (1) for theta over the kept samples, the offsets given."""
    A, y = [], []
    for t in trajectories:
        a, b, idx = design(t, offsets[t.key])
        ok = keep[t.key][idx]
        A.append(a[ok].reshape(-1, len(PARAMETERS)))
        y.append(b[ok].reshape(-1))
    theta, *_ = np.linalg.lstsq(np.concatenate(A), np.concatenate(y), rcond=None)
    return theta


def inliers(trajectories: list[Trajectory], theta: np.ndarray, offsets: dict[int, float]) -> dict[int, np.ndarray]:
    """The samples whose residual lies within ``REJECT_SIGMA`` robust standard deviations on every
    axis (the scale pooled over the trajectories); samples GT does not cover count as kept."""
    parts = {t.key: residual(t, theta, offsets[t.key]) for t in trajectories}
    pooled = np.concatenate([r for r, _ in parts.values()])
    centre = np.median(pooled, 0)
    scale = MAD_TO_STD * np.median(np.abs(pooled - centre), 0)
    out = {}
    for t in trajectories:
        r, idx = parts[t.key]
        keep = np.ones(len(t.dvl.t), dtype=bool)
        keep[idx] = within(r, centre, scale)
        out[t.key] = keep
    return out


def summarise(trajectories: list[Trajectory], theta: np.ndarray, offsets: dict[int, float],
              keep: dict[int, np.ndarray], time_offsets: bool) -> Calibration:
    """The fit's standard errors (Gauss-Newton, theta and each d), the residual RMS and the
    rejected epochs."""
    rows, residuals, before, by_traj = [], [], [], {}
    names = [t.key for t in trajectories]
    n_par = len(PARAMETERS) + (len(names) if time_offsets else 0)
    for j, t in enumerate(trajectories):
        d = offsets[t.key]
        A, y, idx = design(t, d)
        ok = keep[t.key][idx]
        r = (y - A @ theta)[ok]
        J = np.zeros((len(r), 3, n_par))
        J[:, :, :len(PARAMETERS)] = -A[ok]
        if time_offsets:  # d(residual)/dd at the kept samples, by central differences
            plus, i_plus = residual(t, theta, d + OFFSET_STEP_S)
            minus, i_minus = residual(t, theta, d - OFFSET_STEP_S)
            common = np.intersect1d(np.intersect1d(idx[ok], i_plus), i_minus)
            deriv = (plus[np.searchsorted(i_plus, common)] - minus[np.searchsorted(i_minus, common)]) / (2 * OFFSET_STEP_S)
            sel = np.isin(idx[ok], common)
            J, r = J[sel], r[sel]
            J[:, :, len(PARAMETERS) + j] = deriv
        rows.append(J.reshape(-1, n_par))
        residuals.append(r.reshape(-1))
        by_traj[t.key] = np.sqrt(np.mean(r**2, 0))
        stamped = t.gt.covers(t.dvl.t) & np.isfinite(t.dvl.v).all(1)
        before.append(t.dvl.v[stamped] - t.gt.at(t.dvl.t[stamped]).v_body)
    J, r = np.concatenate(rows), np.concatenate(residuals)
    dt = float(np.median(np.concatenate([np.diff(t.dvl.t) for t in trajectories])))
    inflation = float(np.mean(identify([x.reshape(-1, 3) for x in residuals], dt).inflation))
    sigma2 = r @ r / (len(r) - n_par)
    cov = sigma2 * inflation * np.linalg.inv(J.T @ J)
    sd = np.sqrt(np.diag(cov))
    lever_x = PARAMETERS.index("lever_x_m")
    offset_se, corr = {}, {}
    for j, n in enumerate(names):
        k = len(PARAMETERS) + j
        offset_se[n] = float(sd[k]) if time_offsets else 0.0
        corr[n] = float(cov[k, lever_x] / (sd[k] * sd[lever_x])) if time_offsets else 0.0
    rejected = {t.key: t.dvl.t[~keep[t.key]].tolist() for t in trajectories}
    return Calibration(theta, sd[:len(PARAMETERS)], cov[:len(PARAMETERS), :len(PARAMETERS)], offsets, offset_se, corr, rejected,
                       np.sqrt(np.mean(np.concatenate(before) ** 2, 0)), np.sqrt(np.mean(r.reshape(-1, 3) ** 2, 0)),
                       by_traj)


def offsets_given(calibration: Calibration, trajectories: list[Trajectory]) -> dict[int, tuple[float, float]]:
    """Each trajectory's DVL clock offset and its standard error under a calibration's theta: the
    calibration's own for the trajectories it was fitted on, a fit of d alone (``fit_offset``,
    outliers rejected) for the others."""
    out = {}
    for t in trajectories:
        if t.key in calibration.offsets:
            out[t.key] = (calibration.offsets[t.key], calibration.offset_se[t.key])
            continue
        alone = calibrate_offset(t, calibration.theta)
        out[t.key] = (alone.offsets[t.key], alone.offset_se[t.key])
    return out


def calibrate_offset(traj: Trajectory, theta: np.ndarray) -> Calibration:
    """One trajectory's d (with its standard error and the rejected epochs) under a fixed theta."""
    keep = {traj.key: np.ones(len(traj.dvl.t), dtype=bool)}
    offset = {traj.key: traj.dvl.time_offset}
    for iteration in range(MAX_ITERATIONS):
        offset = {traj.key: fit_offset(traj, theta, keep[traj.key], None if iteration == 0 else offset[traj.key])}
        new = inliers([traj], theta, offset)
        if (new[traj.key] == keep[traj.key]).all():
            break
        keep = new
    cal = summarise([traj], theta, offset, keep, True)
    cal.theta, cal.se = theta, np.zeros(len(PARAMETERS))  # held, not fitted here
    return cal


def recorded_dvl_error(traj: Trajectory, lever_arm: np.ndarray, C_bd: np.ndarray, states: list[str]
                       ) -> dict[str, np.ndarray]:
    """The recorded DVL velocity's own error against GT, in the EKF's DVL error model
    (``dvlprob.nav.measurements``, eq. (1)): ``v_dvl - u = s u + [u x] phi`` with
    ``u = C_b^d (v^b + w x l)`` from GT under the configured lever arm and mounting (when each
    sample measures), fitted by least squares through the origin over the trajectory, for the
    blocks of ``states`` among ``scale_factor`` and ``misalignment`` (``{name: (1,) or (3,)
    [rad]}``). A velocity says nothing of beam biases, so they are not fitted."""
    u = traj.gt_at_dvl(lever_arm, C_bd)
    columns = {"scale_factor": u[:, :, None], "misalignment": skew(u)}
    fitted = [k for k in columns if k in states]
    if not fitted:
        return {}
    ok = np.isfinite(traj.dvl.v).all(1)
    A = np.concatenate([columns[k][ok] for k in fitted], axis=2).reshape(3 * int(ok.sum()), -1)
    theta, *_ = np.linalg.lstsq(A, (traj.dvl.v - u)[ok].reshape(-1), rcond=None)
    sizes = np.cumsum([0] + [columns[k].shape[2] for k in fitted])
    return {k: theta[a:b] for k, a, b in zip(fitted, sizes, sizes[1:])}
