"""``python -m dvlprob replay OVERRIDES [--speed N] [--out DIR] [--bag OUT]``: a mission's
tables streamed through the navigator (``dvlprob.nav.navigator``) in stamp order, as a vehicle
would feed it, with the estimator trained (or loaded from the cache) as a run trains it and called
per ping (``dvlprob.run.pings``).

The test missions of the config (``data.test``) are replayed one after the other with the run's
inputs: the beams a run sees, the run's aiding, its start. Each epoch's solution is appended to
``DIR/replay_<name>.csv`` and flushed every ``FLUSH_S`` of wall time; the track is written as
GeoJSON at the end. A progress bar shows the real-time factor; the summary gives the per-ping
latency (the estimator's call and the filter's step), the late and skipped counts and the peak
memory. ``--speed N`` paces the replay to N x real time by the data's stamps; by default it runs as
fast as it can. ``--bag OUT`` also writes the solution as a ROS 2 MCAP bag (``dvlprob.run.rosout``),
epoch by epoch. The ``nav`` group says how late a sample may come (``nav.max_delay_s``) and, with
``ekf.smoother=rts``, the fixed-lag smoother's lag (``nav.smoother_lag_s``), whose epochs go to
``DIR/replay_<name>_smoothed.csv`` as they leave its window. Ctrl-C keeps what was solved (the CSV
is flushed) and exits 130."""

from __future__ import annotations

import contextlib
import csv
import json
import logging
import resource
import time
from array import array
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from dvlprob.beams import synthesize_beams
from dvlprob.build import JobParts
from dvlprob.data.trajectory import Recording, Trajectory
from dvlprob.estimators import Estimator
from dvlprob.nav.mission import simulate_aiding
from dvlprob.nav.navigator import AID, DVL, Navigator, stamp_order
from dvlprob.nav.results import Epoch
from dvlprob.nav.smoother import FixedLagSmoother
from dvlprob.random_streams import AIDING, stream
from dvlprob.run import job
from dvlprob.run.pings import EstimatorPings, latency_ms

log = logging.getLogger(__name__)
#: Seconds of wall time between flushes of the solution file.
FLUSH_S = 2.0
#: The solution file's columns.
COLUMNS = ("t", "ping", "lat_deg", "lon_deg", "alt_m", "v_north", "v_east", "v_down", "roll_deg", "pitch_deg",
           "yaw_deg", "status", "nis")


def trained(parts: JobParts, params: dict[str, Any]) -> tuple[Estimator, list[Trajectory]]:
    """The estimator trained as ``run.job.compute`` trains it (the model cache's when there), and
    the test missions prepared as the run prepares them (``job.prepared_split``)."""
    root, train, test, _, data = job.prepared_split(parts)
    pairs, _ = job.training_set(parts, params, root, train, data)
    estimator, _ = job.trained_estimator(parts, params, root, pairs, parts.new_estimator(), data)
    return estimator, test


def row(e: Epoch) -> list:
    euler = np.rad2deg(e.euler)
    return [repr(e.t), e.ping, repr(float(np.rad2deg(e.pos[0]))), repr(float(np.rad2deg(e.pos[1]))), repr(float(e.pos[2])),
            *(repr(float(x)) for x in e.v_ned), *(repr(float(x)) for x in euler), e.status, repr(float(e.nis))]


class Outputs:
    """Where a replay's epochs go as they are solved: the solution CSV (``COLUMNS``), with the
    fixed-lag smoother's epochs in ``replay_<name>_smoothed.csv`` when it runs, the track kept
    as (lon, lat) for the GeoJSON and, with a bag path, the MCAP bag (``rosout.SolutionBag``) on
    the mission's ``recording`` (its clock, ENU origin and frames)."""

    def __init__(self, out: Path, label: str, smoother: FixedLagSmoother | None, bag: Path | None,
                 recording: Recording = Recording()):
        self.stack = contextlib.ExitStack()
        self.paths = {"ekf": out / f"replay_{label}.csv"}
        if smoother is not None:
            self.paths["smoothed"] = out / f"replay_{label}_smoothed.csv"
        self.files = {k: self.stack.enter_context(p.open("w", newline="")) for k, p in self.paths.items()}
        self.writers = {k: csv.writer(f) for k, f in self.files.items()}
        for w in self.writers.values():
            w.writerow(COLUMNS)
        self.smoother, self.track = smoother, array("d")
        self.bag = None
        if bag is not None:
            from dvlprob.run.rosout import SolutionBag

            self.bag = self.stack.enter_context(SolutionBag(bag, recording))

    def epoch(self, e: Epoch) -> None:
        self.writers["ekf"].writerow(row(e))
        self.track.extend((float(np.rad2deg(e.pos[1])), float(np.rad2deg(e.pos[0]))))
        if self.bag is not None:
            self.bag.write(e)
        if self.smoother is not None:
            self.smoothed(self.smoother.push(e))

    def smoothed(self, epochs: list[Epoch]) -> None:
        for s in epochs:
            self.writers["smoothed"].writerow(row(s))

    def flush(self) -> None:
        for f in self.files.values():
            f.flush()

    def close(self, geojson: Path) -> None:
        """The smoother's last epochs, the GeoJSON, and every file closed."""
        if self.smoother is not None:
            self.smoothed(self.smoother.finish())
        write_geojson(geojson, self.track)
        self.stack.close()


def replay(traj: Trajectory, estimator: Estimator, parts: JobParts, out: Path, speed: float | None = None,
           bag: Path | None = None) -> dict[str, Any]:
    """One mission through a navigator (module docstring); returns its summary."""
    sc = parts.scoring
    setup = sc.setup
    pings = EstimatorPings(estimator, sc.mount, sc.update, sc.T,
                           setup.motion_constraint(float(np.median(np.diff(traj.dvl.t)))))
    start = sc.start.state(traj)
    nav = Navigator(setup.filter(), start, dvl_model=pings, aiding=setup.aiding, max_delay_s=parts.nav.max_delay_s,
                    end=traj.gt.t[-1] if traj.gt is not None else None, limits=setup.limits)
    smoother = None
    if setup.smoother and setup.smoother_lag_s is not None:
        smoother = FixedLagSmoother(setup.smoother_lag_s, setup.layout, start)
    elif setup.smoother:
        log.warning("replay smooths with a fixed lag only: set nav.smoother_lag_s (ekf.smoother=rts over the whole "
                    "mission is the run's)")
    beams, _, _ = synthesize_beams(traj, sc.beams)
    aids = simulate_aiding(traj, setup, stream(AIDING, sc.seed, traj.key)) or []
    imu = traj.imu
    t0, span = float(imu.t[0]), float(imu.t[-1] - imu.t[0])
    stepped: list[tuple[int, float]] = []  # each epoch's ping and the seconds of the push that stepped it
    bar = tqdm(total=round(span), desc=f"replay {traj.label}", unit="s", disable=not parts.progress)
    begin = last_flush = time.perf_counter()
    sink = Outputs(out, traj.label, smoother, bag, traj.recording)

    def push(call, *args) -> None:
        tick = time.perf_counter()
        epochs = call(*args)
        seconds = time.perf_counter() - tick
        for e in epochs:
            sink.epoch(e)
            stepped.append((e.ping, seconds))

    try:
        for kind, i in stamp_order(imu.t, traj.dvl.epochs, aids):
            if kind == AID:
                push(nav.push_aid, aids[i].t, aids[i])
                continue
            if kind == DVL:
                push(nav.push_dvl, traj.dvl.epochs[i], beams[i])
                progress(bar, float(traj.dvl.epochs[i]) - t0, time.perf_counter() - begin)
                continue
            for k in range(i.start, i.stop):
                push(nav.push_imu, imu.t[k], imu.acc[k], imu.gyro[k])
                elapsed, now = float(imu.t[k]) - t0, time.perf_counter()
                if speed and elapsed / speed > now - begin:
                    time.sleep(elapsed / speed - (now - begin))
                if now - last_flush > FLUSH_S:
                    sink.flush()
                    last_flush = now
        push(nav.finish)
        progress(bar, float(bar.total), time.perf_counter() - begin)  # the mission is done
    finally:
        bar.close()
        sink.close(out / f"replay_{traj.label}.geojson")
    seconds = time.perf_counter() - begin
    return {"mission": traj.label, "epochs": len(stepped), "seconds": seconds, "realtime": span / seconds,
            "latency_ms": latency_ms(pings.latency_s, stepped), "counts": nav.counts.as_json(),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "solution": str(sink.paths["ekf"])}


def progress(bar: tqdm, mission_s: float, wall_s: float) -> None:
    """The progress bar at ``mission_s`` seconds of the mission (whole seconds, as ``load`` counts
    its trajectories), with the real-time factor so far; tqdm draws it at most every
    ``mininterval``."""
    done = min(int(mission_s), bar.total)
    if done > bar.n:
        bar.set_postfix_str(f"{mission_s / max(wall_s, 1e-9):.0f}x real time", refresh=False)
        bar.update(done - bar.n)


def write_geojson(path: Path, track: array) -> None:
    """The solution's track (lon, lat [deg] pairs, flat) as a GeoJSON LineString (RFC 7946)."""
    coords = [[track[k], track[k + 1]] for k in range(0, len(track), 2)]
    path.write_text(json.dumps({"type": "Feature", "properties": {"epochs": len(coords)},
                                "geometry": {"type": "LineString", "coordinates": coords}}))


def summary_line(s: dict[str, Any]) -> str:
    lat = s["latency_ms"] or {"p50": np.nan, "p99": np.nan, "max": np.nan}
    c = s["counts"]
    return (f"mission {s['mission']}: {s['epochs']} epochs in {s['seconds']:.1f} s ({s['realtime']:.0f}x real time); "
            f"per-ping latency p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms, max {lat['max']:.2f} ms; "
            f"late {c['late']}, skipped {c['skipped']}, reordered {c['reordered']}; peak RSS {s['peak_rss_mb']:.0f} MB; "
            f"solution {s['solution']}")
