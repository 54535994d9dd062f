"""Water Linked DVL A50/A125 JSON reports (``--topic dvl_json=TOPIC``): the drivers publish each
velocity report of the DVL's TCP protocol as it came, one ``std_msgs/String`` per report, beside
their DVL message. The report carries what the message does not: the velocity covariance
(``covariance``, 3 x 3, (m/s)^2), the figure of merit (``fom``, m/s) and the time the velocity is
valid at (``time_of_validity``, the centre of the bottom reflection, Unix us; protocol json_v3).
Reports of another ``type`` (dead reckoning, command responses) are skipped.

A ``std_msgs/String`` has no header: a report joins the DVL ping recorded nearest to it in the
bag (both are published from one report, microseconds apart), within ``JOIN_FRACTION`` of the
pings' median interval, and only where the report's velocity is the ping's.
"""

from __future__ import annotations

import json

import numpy as np

#: A report joins a ping recorded within this fraction of the median ping interval of it.
JOIN_FRACTION = 0.5
#: A report's velocity and its ping's agree to this [m/s] (the driver copies the report's floats).
SAME_VELOCITY_MPS = 1e-9
#: Nanoseconds per microsecond (the reports' times are us).
NS_PER_US = 1_000


def parse(text: str) -> dict[str, np.ndarray] | None:
    """One report's velocity (3,), velocity_valid, covariance (9,) (NaN without), fom, altitude (NaN
    when the DVL says -1) and time_of_validity [us since the epoch, exact in a float64 until 2255]
    (-1 without); None for a report that is not a velocity report or not JSON."""
    try:
        r = json.loads(text)
    except (json.JSONDecodeError, TypeError):
        return None
    if not isinstance(r, dict) or r.get("type", "velocity") != "velocity" or "vx" not in r:
        return None
    cov = np.asarray(r.get("covariance", np.full((3, 3), np.nan)), dtype=float).reshape(9)
    altitude = float(r.get("altitude", -1.0))
    return {"v": np.array([r["vx"], r["vy"], r["vz"]], dtype=float), "velocity_valid": float(bool(r.get("velocity_valid"))),
            "cov": cov, "fom": float(r.get("fom", np.nan)), "altitude": altitude if altitude >= 0 else np.nan,
            "validity_us": float(int(r["time_of_validity"])) if "time_of_validity" in r else -1.0}


def join(ping_record_ns: np.ndarray, ping_v: np.ndarray, report_record_ns: np.ndarray, report_v: np.ndarray) -> np.ndarray:
    """For each ping (K,), the index of its report (-1: none) by record time and velocity (the
    module's docstring). ``ping_v`` (K, 3) is each message's velocity as recorded."""
    out = np.full(len(ping_record_ns), -1)
    if not len(report_record_ns) or len(ping_record_ns) < 2:
        return out
    window = JOIN_FRACTION * float(np.median(np.diff(np.sort(ping_record_ns))))
    order = np.argsort(report_record_ns, kind="stable")
    t = report_record_ns[order]
    at = np.clip(np.searchsorted(t, ping_record_ns), 1, len(t) - 1) if len(t) > 1 else np.zeros(len(ping_record_ns), int)
    for k, (r, i) in enumerate(zip(ping_record_ns, at)):
        near = [j for j in ({i - 1, i} if len(t) > 1 else {0}) if abs(t[j] - r) <= window]
        near = [j for j in near if np.abs(report_v[order[j]] - ping_v[k]).max() <= SAME_VELOCITY_MPS]
        if near:
            out[k] = order[min(near, key=lambda j: abs(t[j] - r))]
    return out
