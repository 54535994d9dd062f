"""Self-supervised training labels (``data.truth=smoothed``): learn the DVL where no reference
velocity exists.

For each training trajectory the label is the RTS-smoothed velocity of the self-calibrating
filter run on that trajectory's own beams and IMU: LS with its honest R through the beam update
(``ls_selfcal``), with the DVL error states of ``data.labels.dvl_states`` and the aiding a survey
has in post-processing (``data.labels.aiding``: depth, and a position fix every
``ekf.fix_interval_s`` at ``ekf.fix_std_m``, as from a USBL). GT gives only the initial state and
the simulated aids, as at a surface start with GNSS; a log's mission without GT starts at its
first fix and is aided by its own depth and fixes (``nav.mission``). The label is what the DVL should have read:
the smoothed velocity at the DVL's point in its configured frame,
``C_b^d (C_hat^T v_hat^n + (w_ib - b_g) x l)`` (``dvlprob.dvl.velocity_at_dvl``).
``data.labels.source=gt`` gives GT there instead: what a perfect post-processing would give, the
bound on what any self-supervised label can do for a model.

A trajectory that ``check-data`` flags (``dvlprob.calibration.checks.check_trajectory``) is left out of the labelled
set unless ``data.labels.include_flagged`` lists it. ``label_quality`` compares the labels with
GT, where GT exists, so that every result can be traced to the quality of its labels.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from dvlprob.calibration.checks import ChecksLeverArm, check_trajectory
from dvlprob.data.trajectory import Trajectory, label_order
from dvlprob.dvl import least_squares, velocity_at_dvl
from dvlprob.estimators.base import Estimator
from dvlprob.nav.measurements import DVLMount, beam_updates
from dvlprob.nav.mission import FilterSetup, Start, navigate, simulate_aiding
from dvlprob.random_streams import LABEL_AIDING, stream

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Labeller:
    """How a run labels its training trajectories (module docstring): the labels' ``source``
    (``data.labels.source``: smoothed or gt); the flagged trajectories labelled anyway
    (``include_flagged``) and the checks' lever arm (``checks``); for smoothed labels the filter's
    ``setup`` (beam update, ``data.labels.dvl_states`` and ``aiding``, RTS), the DVL's ``mount``
    and beam geometry ``T``, the ``sensor`` whose beams go in (LS with its honest R), the
    ``start`` and the ``seed`` of the simulated aiding."""

    source: str
    mount: DVLMount
    T: np.ndarray
    setup: FilterSetup
    sensor: Estimator
    checks: ChecksLeverArm
    start: Start = Start()
    include_flagged: tuple[int | str, ...] = ()
    seed: int = 0


def select(train: list[Trajectory], how: Labeller, source: str | None = None
           ) -> tuple[list[Trajectory], dict[int, list[str]]]:
    """The training trajectories that get labels, and those left out with the ``check-data``
    flags that left them out (the checks' lever arm as ``check-data``'s, ``how.checks``; a flagged
    trajectory in ``how.include_flagged`` is kept, and logged as such). The smoother's labels need
    every check (they come from the IMU); GT labels only the DVL's (the beams are the recorded
    DVL's, the label is GT's); ``source`` (default ``how.source``) says which. Raises when none is
    left, naming the key."""
    gt = (source or how.source) == "gt"  # GT labels need no IMU
    with_gt = [t for t in train if t.gt is not None]
    lever_arm = how.checks.of(with_gt) if with_gt else how.checks.configured
    used, left_out = [], {}
    for traj in train:
        if traj.gt is None:  # a mission of a log without GT: nothing to check it against, labelled as it is
            if gt:
                left_out[traj.key] = ["no GT: GT labels need GT"]
                continue
            log.info("trajectory %s has no GT: labelled from its own depth and fixes, unchecked", traj.key)
            used.append(traj)
            continue
        flags = check_trajectory(traj, lever_arm, imu=not gt)["flags"]
        if flags and traj.key not in how.include_flagged:
            left_out[traj.key] = flags
            log.warning("trajectory %s left out of the set with %s labels (check-data: %s)",
                        traj.key, "GT" if gt else "smoothed", "; ".join(flags))
            continue
        if flags:
            log.warning("trajectory %s is flagged (check-data: %s) and labelled on purpose "
                        "(data.labels.include_flagged)", traj.key, "; ".join(flags))
        used.append(traj)
    if not used:
        raise ValueError(f"data.truth=smoothed: check-data flags every training trajectory ({sorted(left_out, key=label_order)}); "
                         "list those to label anyway in data.labels.include_flagged")
    log.info("%s labels from trajectories %s", "GT" if gt else "smoothed", [t.key for t in used])
    return used, left_out


def label_velocity(traj: Trajectory, beams: np.ndarray, how: Labeller) -> np.ndarray:
    """The labels of ``how.source``: ``smoothed_velocity``, or GT at the DVL (``gt``, the bound
    of any self-supervised label). ``(M, 3)`` [m/s]."""
    if how.source == "gt":
        return gt_labels(traj, how.mount)
    return smoothed_velocity(traj, beams, how)


def gt_labels(traj: Trajectory, mount: DVLMount) -> np.ndarray:
    """GT's velocity at the DVL of ``mount`` in its frame when each ping measures
    (``Trajectory.gt_at_dvl``), ``(M, 3)`` [m/s]."""
    return traj.gt_at_dvl(mount.lever_arm, mount.C_bd)


def smoothed_velocity(traj: Trajectory, beams: np.ndarray, how: Labeller, sensor: Estimator | None = None
                      ) -> np.ndarray:
    """The label of each ping of ``traj`` from its beams (M, 4): the smoothed velocity at the DVL
    (M, 3) [m/s], NaN on pings before the filter starts (the first epoch is its GT start). The
    beams go into the filter as ``how.sensor`` (LS with its honest R) sees them, or corrected by
    ``sensor``'s ``predict_beams`` with its variances (an EM-style second pass,
    ``benchmarks/label_iteration.py``)."""
    corrected, variance = (sensor or how.sensor).predict_beams(beams)
    mount = how.mount
    aids = simulate_aiding(traj, how.setup, stream(LABEL_AIDING, how.seed, traj.key))
    _, sm = navigate(traj, beam_updates(corrected, variance, how.T, mount), how.setup, aids, how.start.state(traj))
    imu = np.searchsorted(traj.imu.t, sm.t, side="right") - 1  # the last IMU sample at each epoch
    v_body = np.einsum("eji,ej->ei", sm.C, sm.v_ned)
    label = np.full((len(traj.dvl.t), 3), np.nan)
    label[sm.ping] = velocity_at_dvl(v_body, traj.imu.gyro[imu] - sm.b_g, mount.lever_arm, mount.C_bd)
    return label


def label_quality(trajs: list[Trajectory], labels: list[np.ndarray], beams: list[np.ndarray], how: Labeller
                  ) -> dict[str, Any]:
    """The labels' error against GT at the DVL (``velocity_at_dvl`` of GT, ``how.mount``), pooled
    over the labelled pings of the trajectories with GT: ``{rmse, mean}`` per axis, and the same
    for raw LS on the same beams (what the labels improve on); ``pings`` counts them all. Without
    GT anywhere, only ``pings`` and the reason."""
    pings = int(sum(np.isfinite(x).all(1).sum() for x in labels))
    judged = [(t, label, b) for t, label, b in zip(trajs, labels, beams) if t.gt is not None]
    if not judged:
        return {"pings": pings, "reason": "no GT on the labelled trajectories: their quality is not known"}
    label_err, ls_err = [], []
    for traj, label, b in judged:
        u = gt_labels(traj, how.mount)
        ok = np.isfinite(label).all(1)
        label_err.append(label[ok] - u[ok])
        ls_err.append(least_squares(b, how.T).velocity[ok] - u[ok])

    def stats(errors: list[np.ndarray]) -> dict[str, dict[str, float]]:
        e = np.concatenate(errors)
        e = e[np.isfinite(e).all(1)]
        return {"rmse": dict(zip("xyz", map(float, np.sqrt(np.mean(e**2, 0))))),
                "mean": dict(zip("xyz", map(float, e.mean(0))))}

    return {**stats(label_err), "raw_ls": stats(ls_err), "pings": pings}


def quality_table(rows: dict[Any, dict[str, Any]]) -> str:
    """``label_quality`` results as a table: per row (a trajectory, or all) the labels' RMSE and
    mean error per axis beside raw LS's."""
    def cells(q: dict[str, Any]) -> str:
        return "  ".join(" ".join(f"{q[k][a]:+.4f}" if k == "mean" else f"{q[k][a]:.4f}" for a in "xyz")
                         for k in ("rmse", "mean"))

    out = [f"{'traj':>5} {'labels RMSE x/y/z':>22} {'labels mean x/y/z':>24}   {'raw LS RMSE x/y/z':>22} "
           f"{'raw LS mean x/y/z':>24}  [m/s]"]
    out += [f"{n!s:>5} {cells(q)}   {cells(q['raw_ls'])}" if "rmse" in q else f"{n!s:>5} {q['reason']}"
            for n, q in rows.items()]
    return "\n".join(out)
