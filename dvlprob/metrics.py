"""Error metrics."""

from __future__ import annotations

import numpy as np

AXES = ("x", "y", "z")


def velocity_rmse(estimate: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """Per-axis RMSE and the RMSE of the error norm, ``sqrt(mean ||v_hat - v||^2)`` [m/s],
    over pings with a finite estimate. ``(N, 3), (N, 3) -> {"x", "y", "z", "norm"}``."""
    ok = np.isfinite(estimate).all(axis=1)
    if not ok.any():
        raise ValueError("no finite velocity estimate to score")
    err = estimate[ok] - reference[ok]
    out = {a: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, a in enumerate(AXES)}
    out["norm"] = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    return out
