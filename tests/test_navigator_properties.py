"""Fault schedules that we did not think of (issue 49): Hypothesis draws one to three faults over
the 120 s mission of ``tests/test_navigator_faults.py`` (non-finite values and stamps, spikes,
repeated samples, IMU gaps, clock jumps both ways, DVL outages, fixes and depths far off), all
before 55 s. For every schedule the navigator raises nothing, x and P stay finite and P symmetric
positive definite, every pushed sample is used or counted, and 60 s after the last fault the
final position error is within 1.2x of the clean run's (and 1 m). The fast tier draws a few
schedules, the slow tier many."""

import bisect
import copy
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from tests.test_navigator_faults import AID, DVL, IMU, clean, mission, navigate, offset_m, shifted  # noqa: F401 (fixtures)

KINDS = ("imu_nan", "imu_inf", "stamp_nan", "acc_spike", "gyro_spike", "imu_twice", "imu_gap", "jump_forward",
         "jump_back", "dvl_outage", "dvl_nan", "fix_far", "depth_far")
FAULT = st.tuples(st.sampled_from(KINDS), st.floats(5.0, 50.0), st.floats(0.0, 1.0))
SCHEDULE = st.lists(FAULT, min_size=1, max_size=3)


def inject(events, schedule):
    """The events with each fault (kind, at [s] of the clean mission's clock, size in [0, 1]) of
    the schedule applied. Every fault is placed by the clean stamps (a clock jump moves those
    after it) and applied from the last to the first, so that what one removes, inserts or
    shifts leaves the places of those before it as they were."""
    events, stamps = copy.deepcopy(events), [e[0] for e in events]
    for kind, at, size in sorted(schedule, key=lambda f: f[1], reverse=True):
        first = bisect.bisect_left(stamps, at)
        if kind in ("imu_nan", "imu_inf", "acc_spike", "gyro_spike", "stamp_nan", "imu_twice"):
            i = next(i for i in range(first, len(events)) if events[i][1] == IMU)
            t, _, (a, g) = events[i]
            a, g = a.copy(), g.copy()
            if kind == "imu_nan":
                a[int(3 * size) % 3] = np.nan
            elif kind == "imu_inf":
                g[int(3 * size) % 3] = np.inf
            elif kind == "acc_spike":
                a = a * 10 ** (3 + 3 * size)
            elif kind == "gyro_spike":
                g = g + 20.0 + 100 * size
            events[i] = (np.nan if kind == "stamp_nan" else t, IMU, (a, g))
            if kind == "imu_twice":
                events.insert(i, events[i])
        elif kind in ("imu_gap", "dvl_outage"):
            stream, seconds = (IMU, 1 + 4 * size) if kind == "imu_gap" else (DVL, 20 * size)
            end = bisect.bisect_left(stamps, at + seconds)
            events = events[:first] + [e for e in events[first:end] if e[1] != stream] + events[end:]
        elif kind in ("jump_forward", "jump_back"):
            shift = (1 if kind == "jump_forward" else -1) * (20.0 + 3600.0 * size)
            events = events[:first] + [shifted(e, shift) for e in events[first:]]
        else:
            for i in range(first, len(events)):
                t, k, m = events[i]
                name = type(m).__name__
                if kind == "dvl_nan" and k == DVL:
                    part = m.parts[0] if hasattr(m, "parts") else m
                    part.z[:] = np.nan
                    break
                if k == AID and ((kind == "fix_far" and name == "PositionFix") or (kind == "depth_far" and name == "DepthMeasurement")):
                    m = copy.copy(m)
                    if kind == "fix_far":
                        m.lat = m.lat + (100 + 1e4 * size) / 6.37e6
                    else:
                        m.z = m.z + 50 + 500 * size
                    events[i] = (t, k, m)
                    break
    return events


def check(mission, clean, schedule, blocks=False):
    traj, setup, start, events = mission
    faulted = inject(events, schedule)
    epochs, counts = navigate(setup, start, faulted, blocks)  # raises nothing
    last = epochs[-1]
    assert np.isfinite(last.pos).all() and np.isfinite(last.v_ned).all() and np.isfinite(last.P).all()
    assert np.allclose(last.P, last.P.T, rtol=0, atol=1e-12 * np.abs(last.P).max())
    assert np.linalg.eigvalsh(last.P).min() > 0
    pushed = len(faulted)
    used = counts.imu + counts.dvl + counts.aid
    dropped = counts.nonfinite + counts.out_of_range + counts.repeated + counts.late
    assert used + dropped == pushed, (used, dropped, pushed, counts)
    truth = traj.gt_at_pings
    j = int(np.argmin(np.abs(traj.dvl.epochs - (clean[0][-1].t))))
    clean_err = offset_m(clean[0][-1].pos, (truth.lat[j], truth.lon[j], truth.alt[j]))
    err = offset_m(last.pos, (truth.lat[j], truth.lon[j], truth.alt[j]))
    assert err <= max(1.2 * clean_err, clean_err + 1.0), (schedule, err, clean_err, counts)


@settings(max_examples=4, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(schedule=SCHEDULE)
def test_a_few_fault_schedules(mission, clean, schedule):
    check(mission, clean, schedule)


@pytest.mark.slow
@settings(max_examples=int(os.environ.get("FAULT_EXAMPLES", 20)), deadline=None, suppress_health_check=list(HealthCheck))
@given(schedule=SCHEDULE)
def test_many_fault_schedules(mission, clean, schedule):
    """As the fast tier's, each run of IMU samples pushed as one block (the door's vectorized path)."""
    check(mission, clean, schedule, blocks=True)


def test_a_clock_set_an_hour_back_then_a_nan_at_the_same_time(mission, clean):
    """Shrunk from the slow tier's schedules (it found the injector placing a fault on a clock an
    earlier jump had moved): the clock 3620 s back at 5 s, and a NaN in the IMU sample there."""
    check(mission, clean, [("jump_back", 5.0, 1.0), ("imu_nan", 5.0, 0.0)])
