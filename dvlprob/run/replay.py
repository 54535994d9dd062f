"""``python -m dvlprob replay OVERRIDES [--speed N] [--max-delay S] [--out DIR] [--bag OUT]``: a mission's
tables streamed through the navigator (``dvlprob.nav.navigator``) in stamp order, as a vehicle
would feed it, with the estimator trained (or loaded from the cache) as a run trains it and called
per ping (``dvlprob.run.pings``).

The test missions of the config (``data.test``) are replayed one after the other with the run's
inputs: the beams a run sees, the run's aiding, its start. Each epoch's solution is appended to
``DIR/replay_<name>.csv`` and flushed every ``FLUSH_S`` of wall time; the track is written as
GeoJSON at the end. A progress bar shows the real-time factor; the summary gives the per-ping
latency (the estimator's call and the filter's step), the late and skipped counts and the peak
memory. ``--speed N`` paces the replay to N x real time by the data's stamps; by default it runs as
fast as it can. ``--bag OUT`` also writes the solution as a ROS 2 MCAP bag (``dvlprob.run.rosout``).
Ctrl-C keeps what was solved (the CSV is flushed) and exits 130."""

from __future__ import annotations

import csv
import json
import resource
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from dvlprob.beams import synthesize_beams
from dvlprob.build import dvl_mount, filter_setup
from dvlprob.config import Config
from dvlprob.data.trajectory import Trajectory
from dvlprob.dvl import beam_matrix
from dvlprob.estimators import Estimator
from dvlprob.nav.mission import simulate_aiding, start_state
from dvlprob.nav.navigator import AID, DVL, Navigator, stamp_order
from dvlprob.nav.results import Epoch
from dvlprob.random_streams import AIDING, stream
from dvlprob.run import job
from dvlprob.run.pings import EstimatorPings, latency_ms

#: Seconds of wall time between flushes of the solution file.
FLUSH_S = 2.0
#: The solution file's columns.
COLUMNS = ("t", "ping", "lat_deg", "lon_deg", "alt_m", "v_north", "v_east", "v_down", "roll_deg", "pitch_deg",
           "yaw_deg", "status", "nis")


def trained(cfg: Config, params: dict[str, Any]) -> tuple[Estimator, list[Trajectory]]:
    """The estimator trained as ``run.job.compute`` trains it (the model cache's when there), and
    the test missions prepared as the run prepares them (``job.prepared_split``)."""
    root, train, test, _, data = job.prepared_split(cfg)
    pairs, _ = job.training_set(cfg, params, root, train, data)
    estimator, _ = job.trained_estimator(cfg, params, root, pairs, job.build_estimator(cfg), data)
    return estimator, test


def row(e: Epoch) -> list:
    euler = np.rad2deg(e.euler)
    return [repr(e.t), e.ping, repr(float(np.rad2deg(e.pos[0]))), repr(float(np.rad2deg(e.pos[1]))), repr(float(e.pos[2])),
            *(repr(float(x)) for x in e.v_ned), *(repr(float(x)) for x in euler), e.status, repr(float(e.nis))]


def replay(traj: Trajectory, estimator: Estimator, cfg: Config, out: Path, speed: float | None = None,
           bag: Path | None = None, max_delay_s: float = 0.0) -> dict[str, Any]:
    """One mission through a navigator (module docstring); returns its summary."""
    setup = filter_setup(cfg.ekf)
    mount = dvl_mount(cfg.dvl)
    pings = EstimatorPings(estimator, mount, cfg.ekf.update, beam_matrix(cfg.dvl.beam_pitch_deg, cfg.dvl.beam_unit_vectors),
                           setup.motion_constraint(float(np.median(np.diff(traj.dvl.t)))))
    start = start_state(traj, cfg.data.start, cfg.data.start_heading_deg, mount.C_bd)
    nav = Navigator(setup.filter(), start, dvl_model=pings, aiding=setup.aiding, max_delay_s=max_delay_s,
                    end=traj.gt.t[-1] if traj.gt is not None else None)
    beams, _, _ = synthesize_beams(traj, cfg)
    aids = simulate_aiding(traj, setup, stream(AIDING, cfg.seed, traj.number)) or []
    imu, path = traj.imu, out / f"replay_{traj.label}.csv"
    t0, span = float(imu.t[0]), float(imu.t[-1] - imu.t[0])
    track: list[Epoch] = []
    stepped: list[tuple[int, float]] = []  # each epoch's ping and the seconds of the push that stepped it
    bar = tqdm(total=round(span), desc=f"replay {traj.label}", unit="s", disable=not cfg.progress)
    begin = last_flush = time.perf_counter()
    with path.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(COLUMNS)

        def push(call, *args) -> None:
            tick = time.perf_counter()
            epochs = call(*args)
            seconds = time.perf_counter() - tick
            for e in epochs:
                writer.writerow(row(e))
                track.append(e)
                stepped.append((e.ping, seconds))

        try:
            for kind, i in stamp_order(imu.t, traj.dvl.epochs, aids):
                if kind == AID:
                    push(nav.push_aid, aids[i].t, aids[i])
                    continue
                if kind == DVL:
                    push(nav.push_dvl, traj.dvl.epochs[i], beams[i])
                    continue
                for k in range(i.start, i.stop):
                    push(nav.push_imu, imu.t[k], imu.acc[k], imu.gyro[k])
                    elapsed, now = float(imu.t[k]) - t0, time.perf_counter()
                    if speed and elapsed / speed > now - begin:
                        time.sleep(elapsed / speed - (now - begin))
                    if now - last_flush > FLUSH_S:
                        file.flush()
                        last_flush = now
                        bar.update(round(elapsed) - bar.n)
                        bar.set_postfix_str(f"{elapsed / (now - begin):.0f}x real time")
            push(nav.finish)
        finally:
            bar.close()
            write_geojson(out / f"replay_{traj.label}.geojson", track)
            if bag is not None:
                from dvlprob.run.rosout import write_solution

                write_solution(bag, track, traj.label)
    seconds = time.perf_counter() - begin
    return {"mission": traj.label, "epochs": len(track), "seconds": seconds, "realtime": span / seconds,
            "latency_ms": latency_ms(pings.latency_s, stepped), "counts": nav.counts.as_json(),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, "solution": str(path)}


def write_geojson(path: Path, track: list[Epoch]) -> None:
    """The solution's track as a GeoJSON LineString (lon, lat in degrees; RFC 7946)."""
    coords = [[float(np.rad2deg(e.pos[1])), float(np.rad2deg(e.pos[0]))] for e in track]
    path.write_text(json.dumps({"type": "Feature", "properties": {"epochs": len(track)},
                                "geometry": {"type": "LineString", "coordinates": coords}}))


def summary_line(s: dict[str, Any]) -> str:
    lat = s["latency_ms"] or {"p50": np.nan, "p99": np.nan, "max": np.nan}
    c = s["counts"]
    return (f"mission {s['mission']}: {s['epochs']} epochs in {s['seconds']:.1f} s ({s['realtime']:.0f}x real time); "
            f"per-ping latency p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms, max {lat['max']:.2f} ms; "
            f"late {c['late']}, skipped {c['skipped']}, reordered {c['reordered']}; peak RSS {s['peak_rss_mb']:.0f} MB; "
            f"solution {s['solution']}")
