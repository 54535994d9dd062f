"""Does a trajectory's own data accept the common installation? Each trajectory's own fit of
eq. (1) of ``dvlprob.calibration.calibrate`` (its lever arm, scale, mounting and clock offset) against the
common one, by the chi-square of their lever arms, the part that moves GT to the IMU's point
(``dvlprob.calibration.installation``):

    chi2_i = (l_i - l)^T Sigma_i^-1 (l_i - l) / phi,    p_i = P(chi2(3) > chi2_i)

with Sigma_i the lever arm's covariance of trajectory i's own fit (its residuals' AR(1)
correction, ``dvlprob.calibration.ar1``) and phi the dispersion of the training trajectories, which share one
rigid installation: the median of their chi2_i (phi = 1) over the median of chi2(3), at least 1
(Birge's ratio, Birge 1932); with fewer than ``MIN_SHARED`` training trajectories phi is unknown and the test
decides nothing (``rejects_common`` null, ``p_value`` the AR(1) one). On A-KIT, 1-11's AR(1)-corrected chi2 are 6.4x their 3 degrees of
freedom on average (the residuals are correlated beyond AR(1), and GT's velocity disagrees with
GT's positions per trajectory), so without phi a rigid vehicle would reject its own installation
on 6 of 13 trajectories. The test neglects the common fit's own covariance (13x smaller on A-KIT),
so it errs towards accepting. A trajectory with ``p < REJECT_P`` whose lever arm differs by more
than ``LEVER_TOLERANCE_M`` rejects the common installation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.special import chdtrc, chdtri

from dvlprob.calibration.calibrate import PARAMETERS, Calibration, cached_calibration
from dvlprob.data.trajectory import Trajectory

#: The lever arm's entries of theta (``dvlprob.calibration.calibrate.PARAMETERS``).
LEVER = slice(PARAMETERS.index("lever_x_m"), PARAMETERS.index("lever_z_m") + 1)
DOF = LEVER.stop - LEVER.start
#: A trajectory whose own data reject the common lever arm at 99% is not moved by it.
REJECT_P = 0.01
#: A lever arm closer than this to the common one (every axis) is the same installation whatever
#: its p: 0.1 m in a 5 deg/s turn (A-KIT's fastest) moves the DVL's velocity 0.009 m/s, under its
#: 0.02 m/s beam noise. The noise-free simulator's missions, one installation, differ by 1-2 cm at
#: p < 1e-3 (interpolation errors are not noise).
LEVER_TOLERANCE_M = 0.1
#: Training trajectories the dispersion needs. A median of 3 says little: A-KIT's 2, 3 and 10
#: give phi = 1 (chi2 1.1, 2.3, 23.1), against 5.7 from all of 1-11, and 3 would then reject it.
MIN_SHARED = 6


def installation_tests(cache_dir: str | None, trajectories: list[Trajectory], common: Calibration, train: list[int],
                       time_offsets: bool) -> dict[int, dict[str, Any]]:
    """Per trajectory with GT: ``{p_value, rejects_common, chi2, dof, p_value_ar1, dispersion,
    lever_arm_m, lever_arm_std_m}`` (module docstring) against ``common``, the dispersion from the
    trajectories of ``train`` among them (None with fewer than ``MIN_SHARED``: then nothing is rejected)."""
    raw: dict[int, tuple[float, Calibration]] = {}
    for t in trajectories:
        if t.gt is None:
            continue
        own = cached_calibration(cache_dir, [t], time_offsets)
        d = own.theta[LEVER] - common.theta[LEVER]
        raw[t.key] = (float(d @ np.linalg.solve(own.cov[LEVER, LEVER], d)), own)
    shared = [chi2 for n, (chi2, _) in raw.items() if n in train]
    phi = max(1.0, float(np.median(shared)) / float(chdtri(DOF, 0.5))) if len(shared) >= MIN_SHARED else None
    out = {}
    for n, (chi2, own) in raw.items():
        p = float(chdtrc(DOF, chi2 / (phi or 1.0)))
        far = bool(np.abs(own.theta[LEVER] - common.theta[LEVER]).max() > LEVER_TOLERANCE_M)
        out[n] = {"p_value": p, "rejects_common": (p < REJECT_P and far) if phi else None, "chi2": chi2 / (phi or 1.0), "dof": DOF,
                  "p_value_ar1": float(chdtrc(DOF, chi2)), "dispersion": phi,
                  "lever_arm_m": own.theta[LEVER].tolist(), "lever_arm_std_m": own.se[LEVER].tolist()}
    return out


def table(tests: dict[int, dict[str, Any]]) -> str:
    """One line per trajectory: its own lever arm with std, the chi2 and p against the common one."""
    rows = [f"{'traj':>5} {'own lever arm x/y/z [m]':>26} {'std [m]':>20} {'chi2/phi':>9} {'p':>8} {'p (AR(1))':>9}"]
    for n, r in tests.items():
        rows.append(f"{n:>5} {' '.join(f'{x:8.3f}' for x in r['lever_arm_m']):>26} "
                    f"{' '.join(f'{x:6.3f}' for x in r['lever_arm_std_m']):>20} {r['chi2']:9.1f} {r['p_value']:8.2g} "
                    f"{r['p_value_ar1']:9.2g}" + ("  rejects the common installation" if r["rejects_common"] else ""))
    return "\n".join(rows)
