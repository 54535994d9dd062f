"""The navigator over a long survey, fed one sample at a time, side by side for each mission length:
wall time and real-time factor, peak memory, and the per-ping latency of the estimator in the loop.

    .venv/bin/python benchmarks/long_mission.py [--hours 1,11] [--estimators ls,mogpr_sensor]

Each (mission, estimator) runs in a process of its own, so that its peak RSS is its own. The
mission is made in one-minute chunks as it is fed, never held whole: a lawnmower survey at
``SPEED_MPS`` and ``DEPTH_M``, legs of ``LEG_S`` joined by 180 deg turns at ``TURN_RATE_DPS``, with
an error-free IMU consistent with the navigator's own Earth model (``dvlprob.earth``) and the beams
of eq. (eqn:7) at the paper's bias (0.011 m/s) and noise (0.02 m/s). The IMU is pushed sample by
sample (100 Hz), the DVL ping by ping (1 Hz); the navigator keeps no epoch (the benchmark keeps
running sums of the velocity error and the last position error). MOGPRSensor is trained first on
two simulated 400 s missions (``dvlprob.data.sim``), outside the timed part, with its default
term selection and with every kernel term kept (``mogpr_sensor_all``). Every epoch also goes
through the fixed-lag RTS smoother (``nav.smoother.FixedLagSmoother``, ``--lag``, 60 s by default),
whose velocity error is the table's smoothed RMSE. Beside them, the simulator (``data=sim``) writes
a mission of each length into a temporary folder (``simulate_missions``, its IMU a chunk of
``CHUNK_S`` at a time): its time and peak RSS.

Goals (issue 42), checked in the printed table: the 11-hour peak RSS within 10% of the 1-hour one
and at most 1 GB; LS at least 100x real time, MOGPRSensor at least 20x; MOGPRSensor's per-ping
latency p99 at most 20 ms (the model's call and the filter step of its epoch); and the
simulator's 11-hour peak RSS within 10% of its 1-hour one.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from typing import Iterator

import numpy as np

from dvlprob import earth
from dvlprob.build import dvl_mount, filter_setup
from dvlprob.config import DVLConfig, EKFConfig, SimConfig
from dvlprob.dvl import janus_matrix, simulate_beams
from dvlprob.nav.ins import NavState
from dvlprob.nav.navigator import Navigator
from dvlprob.nav.smoother import FixedLagSmoother
from dvlprob.rotations import euler_to_dcm
from dvlprob.run.pings import EstimatorPings, latency_ms

#: The survey (module docstring): a Snapir-like speed and depth, 10-minute legs, 3 deg/s turns.
SPEED_MPS, DEPTH_M, LEG_S, TURN_RATE_DPS = 1.5, 20.0, 600.0, 3.0
IMU_HZ, DVL_HZ, CHUNK_S = 100.0, 1.0, 60.0
BIAS_MPS, NOISE_MPS = 0.011, 0.02
START = np.array([np.deg2rad(32.8), np.deg2rad(34.95), -DEPTH_M])  # off Haifa, where A-KIT was recorded
GOALS = {"rss_ratio": 1.10, "rss_mb": 1024.0, "ls_rt": 100.0, "mogpr_sensor_rt": 20.0, "mogpr_sensor_all_rt": 20.0,
         "p99_ms": 20.0}


def heading(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heading [rad] and its rate [rad/s] at times t: legs of LEG_S, then a 180 deg turn, the turns
    alternating in direction (a lawnmower)."""
    turn_s = 180.0 / TURN_RATE_DPS
    period = LEG_S + turn_s
    k, s = np.floor_divide(t, period), np.mod(t, period)
    sign = np.where(k % 2 == 0, 1.0, -1.0)
    rate = np.where(s > LEG_S, sign * np.deg2rad(TURN_RATE_DPS), 0.0)
    turned = np.clip(s - LEG_S, 0.0, turn_s) * np.deg2rad(TURN_RATE_DPS)
    base = np.pi * (k % 2)  # each leg heads back along the last
    return base + sign * turned, rate


def chunks(hours: float, seed: int = 0) -> Iterator[tuple[np.ndarray, ...]]:
    """The mission in chunks of CHUNK_S: IMU times (K,), specific force and rate (K, 3), the truth
    at the IMU times (position (K, 3), NED velocity (K, 3), yaw (K,)), and the DVL's stamps (J,)
    and beams (J, 4). The IMU inverts the strapdown equations of ``dvlprob.nav.ins`` at each sample
    (level flight: f^b = C_n^b (dv/dt - g + (2 w_ie + w_en) x v), w_ib^b = w_nb^b + C_n^b w_in)."""
    rng, pos = np.random.default_rng(seed), START.copy()
    n_chunks = int(np.ceil(hours * 3600.0 / CHUNK_S))
    for c in range(n_chunks):
        t = c * CHUNK_S + np.arange(1, int(CHUNK_S * IMU_HZ) + 1) / IMU_HZ
        psi, rate = heading(t)
        v = SPEED_MPS * np.column_stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)])
        dv = SPEED_MPS * rate[:, None] * np.column_stack([-np.sin(psi), np.cos(psi), np.zeros_like(psi)])
        rate_pos = earth.position_rate(pos[0], pos[2], v)
        p = pos + np.cumsum(rate_pos, axis=0) / IMU_HZ
        lat, h = p[:, 0], p[:, 2]
        w_ie, w_en = earth.earth_rate_ned(lat), earth.transport_rate_ned(lat, h, v)
        C_nb = np.swapaxes(euler_to_dcm(np.column_stack([np.zeros_like(psi), np.zeros_like(psi), psi])), 1, 2)
        f_n = dv - earth.gravity_ned(lat, h) + np.cross(2 * w_ie + w_en, v)
        acc = np.einsum("kij,kj->ki", C_nb, f_n)
        gyro = np.column_stack([np.zeros_like(rate), np.zeros_like(rate), rate]) + np.einsum("kij,kj->ki", C_nb, w_ie + w_en)
        ping = np.arange(round(IMU_HZ / DVL_HZ) - 1, len(t), round(IMU_HZ / DVL_HZ))  # the samples at whole seconds
        v_body = np.einsum("kij,kj->ki", C_nb[ping], v[ping])
        beams = simulate_beams(v_body, BIAS_MPS, 0.0, NOISE_MPS, rng)
        yield t, acc, gyro, p, v, psi, t[ping], beams
        pos = p[-1]


def trained(name: str):
    """The estimator ``name`` trained as a run trains it, on two simulated 400 s missions' beams:
    ``ls``, ``mogpr_sensor`` (its defaults: BIC keeps no kernel term on these clean missions, so
    what predicts is the GLS mean) or ``mogpr_sensor_all`` (every kernel term kept, the GP's
    prediction in the loop)."""
    from dvlprob.data.sim import simulate_trajectory
    from dvlprob.estimators import LeastSquares, MOGPRSensor

    if name == "ls":
        return LeastSquares(covariance="propagated", beam_noise_std=NOISE_MPS)
    rng, pairs = np.random.default_rng(1), []
    for n in (1, 2):
        v = simulate_trajectory(n, SimConfig(seed=7)).dvl.v
        pairs.append((simulate_beams(v, BIAS_MPS, 0.0, NOISE_MPS, rng), v))
    beams, v = (np.concatenate(x) for x in zip(*pairs))
    return MOGPRSensor(term_selection="none" if name == "mogpr_sensor_all" else "bic").fit(beams, v)


def navigate(hours: float, name: str, lag_s: float) -> dict:
    """One mission through the navigator with estimator ``name`` and the smoother of lag ``lag_s``
    [s]: the figures of the table."""
    estimator = trained(name)
    ekf = EKFConfig()
    setup = filter_setup(ekf)
    pings = EstimatorPings(estimator, dvl_mount(DVLConfig()), ekf.update, janus_matrix(), setup.motion_constraint(1.0))
    start = NavState(0.0, START.copy(), np.array([SPEED_MPS, 0.0, 0.0]), np.eye(3))
    nav = Navigator(setup.filter(), start, dvl_model=pings)
    smoother = FixedLagSmoother(lag_s, setup.layout, start)
    sq, sq_smoothed, n, final = np.zeros(3), np.zeros(3), 0, None

    def smoothed(out: list) -> None:
        nonlocal sq_smoothed
        for e in out:
            sq_smoothed += (e.v_ned - truth.pop(e.t)) ** 2
    stepped: list[tuple[int, float]] = []  # each epoch's ping and the seconds of the push that stepped it
    truth: dict[float, np.ndarray] = {}
    begin = time.perf_counter()
    for t, acc, gyro, p, v, psi, t_dvl, beams in chunks(hours):
        j = 0
        for k in range(len(t)):
            tick = time.perf_counter()
            epochs = nav.push_imu(t[k], acc[k], gyro[k])
            if j < len(t_dvl) and t_dvl[j] <= t[k]:  # the ping of this instant, after its IMU sample
                truth[t_dvl[j]] = v[k]
                epochs += nav.push_dvl(t_dvl[j], beams[j])
                j += 1
            seconds = time.perf_counter() - tick
            for e in epochs:
                stepped.append((e.ping, seconds))
                sq += (e.v_ned - truth[e.t]) ** 2
                n += 1
                final = (e, p[k])
                smoothed(smoother.push(e))
    nav.finish()
    smoothed(smoother.finish())
    seconds = time.perf_counter() - begin
    e, p = final
    d = earth.ned_displacement(p[0], p[1], p[2], e.pos[0], e.pos[1], e.pos[2])
    latency = latency_ms(pings.latency_s, stepped)
    return {"hours": hours, "estimator": name, "seconds": seconds, "realtime": hours * 3600.0 / seconds,
            "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, "epochs": n,
            "v_rmse": float(np.sqrt(sq.sum() / n)), "v_rmse_smoothed": float(np.sqrt(sq_smoothed.sum() / n)),
            "final_horizontal_m": float(np.hypot(d[0], d[1])),
            "p50_ms": latency["p50"], "p99_ms": latency["p99"], "max_ms": latency["max"],
            "model_p99_ms": float(np.percentile(1e3 * np.array(pings.latency_s), 99)), "counts": nav.counts.as_json()}


def simulate(hours: float) -> dict:
    """The simulator writing one mission of ``hours`` (``simulate_missions``): its time and peak RSS."""
    from dvlprob.data.sim import simulate_missions

    begin = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        simulate_missions(tmp, SimConfig(n_trajectories=1, duration_s=hours * 3600.0))
    return {"hours": hours, "estimator": "simulator", "seconds": time.perf_counter() - begin,
            "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def run_one(*args: str) -> dict:
    """``--one`` (or ``--one-sim``) in a process of its own: its figures."""
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True)
    if out.returncode:
        sys.exit(out.stderr)
    return json.loads(out.stdout.splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", default="1,11")
    parser.add_argument("--estimators", default="ls,mogpr_sensor,mogpr_sensor_all")
    parser.add_argument("--lag", type=float, default=60.0, help="the fixed-lag smoother's lag [s]")
    parser.add_argument("--one", nargs=2, metavar=("HOURS", "ESTIMATOR"), help=argparse.SUPPRESS)
    parser.add_argument("--one-sim", type=float, metavar="HOURS", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(navigate(float(args.one[0]), args.one[1], args.lag)))
        return
    if args.one_sim:
        print(json.dumps(simulate(args.one_sim)))
        return
    rows, hours_list = [], list(map(float, args.hours.split(",")))
    estimators = [name for name in args.estimators.split(",") if name]  # --estimators "": the simulator alone
    for name in estimators:
        for hours in hours_list:
            rows.append(run_one("--one", str(hours), name, "--lag", str(args.lag)))
            r = rows[-1]
            print(f"{r['estimator']:>16} {r['hours']:5.1f} h: {r['seconds']:7.1f} s, {r['realtime']:6.1f}x real time, "
                  f"peak RSS {r['rss_mb']:6.0f} MB, latency p50 {r['p50_ms']:.2f} / p99 {r['p99_ms']:.2f} / max "
                  f"{r['max_ms']:.1f} ms, v RMSE {r['v_rmse']:.4f} m/s (smoothed, {args.lag:g} s lag: "
                  f"{r['v_rmse_smoothed']:.4f}), final {r['final_horizontal_m']:.1f} m, {r['epochs']} epochs", flush=True)
    sims = []
    for hours in hours_list:
        sims.append(run_one("--one-sim", str(hours)))
        print(f"{'simulator':>16} {hours:5.1f} h: {sims[-1]['seconds']:7.1f} s to write, peak RSS {sims[-1]['rss_mb']:6.0f} MB",
              flush=True)
    print("\ngoals:")
    for name in estimators:
        mine = sorted((r for r in rows if r["estimator"] == name), key=lambda r: r["hours"])
        short, long = mine[0], mine[-1]
        ratio = long["rss_mb"] / short["rss_mb"]
        print(f"  {name}: peak RSS {long['hours']:.0f} h / {short['hours']:.0f} h = {ratio:.3f} (goal <= {GOALS['rss_ratio']}), "
              f"{long['rss_mb']:.0f} MB (goal <= {GOALS['rss_mb']:.0f}); real time {min(r['realtime'] for r in mine):.0f}x "
              f"(goal >= {GOALS[name + '_rt']:.0f}x); latency p99 {max(r['p99_ms'] for r in mine):.2f} ms "
              f"(goal <= {GOALS['p99_ms']:.0f})")
    print(f"  simulator: peak RSS {sims[-1]['hours']:.0f} h / {sims[0]['hours']:.0f} h = "
          f"{sims[-1]['rss_mb'] / sims[0]['rss_mb']:.3f} (goal <= {GOALS['rss_ratio']})")


if __name__ == "__main__":
    main()
