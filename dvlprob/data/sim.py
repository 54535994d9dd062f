"""Snapir-like AUV mission simulator, written in the A-KIT layout so the same loader reads it.

Motion is analytic: body speed, heading, pitch, roll, sway and heave are sums of smooth steps
(``S(x) = x - sin(2 pi x) / (2 pi)``, continuous up to the second derivative), so the true
specific force and angular rate follow exactly from the motion (Groves 2013, eqs. 5.31, 5.54):

    w_ib^b = w_nb^b + C_n^b (w_ie^n + w_en^n)
    f_ib^b = C_n^b (dv^n/dt + (2 w_ie^n + w_en^n) x v^n - g^n)

Each IMU sample k is the mean of these over (t[k-1], t[k]] (Simpson's rule on a half-step grid),
the convention the INS (``dvlprob.nav.ins``) assumes. Navigation-grade errors are optional.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterator, List, Optional

import numpy as np

from dvlprob import earth
from dvlprob.data.akit import write_chunked
from dvlprob.data.trajectory import DVLData, GroundTruth, IMUData, Trajectory
from dvlprob.dvl import beam_matrix, mounting_dcm, simulate_beams, velocity_at_dvl
from dvlprob.files import digest
from dvlprob.rotations import euler_rates_to_body_rate, euler_to_dcm, wrap_angle
from dvlprob.units import DEG_PER_HOUR, DEG_PER_SQRT_HOUR, UG


#: What the simulator's mission planner can draw between straight legs (``data.sim.manoeuvres``).
MANOEUVRES = ("turn", "speed", "depth")


@dataclass
class IMUErrorConfig:
    """Navigation-grade IMU errors of the simulator; 1-sigma values of the navigation-grade class
    in Groves 2013, Tables 4.1-4.3 (bias 0.01 deg/h and 50 ug; ARW 0.002 deg/sqrt(h); VRW
    30 ug/sqrt(Hz))."""

    #: Off: an error-free IMU (the truth's specific force and rate).
    enabled: bool = True
    #: Constant gyro bias std [deg/h], drawn per axis and trajectory.
    gyro_bias_dph: float = 0.01
    #: Gyro angle random walk [deg/sqrt(h)].
    gyro_arw_dpsh: float = 0.002
    #: Constant accelerometer bias std [ug], drawn per axis and trajectory.
    accel_bias_ug: float = 50.0
    #: Accelerometer velocity random walk [ug/sqrt(Hz)].
    accel_vrw_ug_rthz: float = 30.0
    #: Output resolution (A-KIT logs 4 decimals: 1e-4); 0 disables quantisation.
    quantization: float = 0.0


@dataclass
class SimBeamsConfig:
    """What the simulated DVL records as its beams (``data.beams=recorded`` on ``data=sim``): eq.
    (eqn:7) on its recorded velocity at its geometry, with the run's ``dvl`` error (``config.load``
    copies it here, so that only such a run has a simulated set of its own)."""

    bias: float = 0.0
    scale_factor: float = 0.0
    noise_std: float = 0.0
    beam_pitch_deg: float = 20.0
    beam_unit_vectors: Optional[List[Any]] = None


@dataclass
class SimConfig:
    """Snapir-like mission simulator (``dvlprob.data.sim``)."""

    #: Missions to simulate (numbered 1..n, each from its own seeded stream).
    n_trajectories: int = 13
    #: Length of each mission [s].
    duration_s: float = 400.0
    #: IMU sampling rate [Hz].
    imu_rate_hz: float = 100.0
    #: GT/DVL samples per trajectory; null: one per second of ``duration_s``, as A-KIT (400 over
    #: 400 s, dt = 400/399 s), so that long missions (``duration_s``) keep the 1 Hz DVL.
    gt_samples: Optional[int] = None
    #: Manoeuvres the mission planner draws between straight legs: ``turn``, ``speed`` (speed
    #: changes), ``depth`` (depth changes, with pitch). Empty: one straight leg at constant speed
    #: and depth, where a DVL scale factor is not observable online.
    manoeuvres: List[str] = field(default_factory=lambda: list(MANOEUVRES))
    #: Missions flown without manoeuvres whatever ``manoeuvres`` says: one straight leg at
    #: constant speed and depth, as a survey line (a test mission that does not observe the DVL).
    straight: List[int] = field(default_factory=list)
    #: Range of the mission's forward speeds [m/s] (A-KIT: 1-2.5).
    speed_min: float = 1.0
    speed_max: float = 2.5
    #: Recorded-DVL white noise std [m/s] on top of the true velocity (0: DVL file = truth).
    dvl_noise_std: float = 0.0
    #: The simulated DVL's clock offset [s]: its sample stamped t is the velocity at t + d (the YAML
    #: ties it to ``dvl.true_time_offset_s``).
    dvl_time_offset_s: float = 0.0
    #: Where the simulated DVL sits (body frame, m) and how it is turned (roll, pitch, yaw of
    #: its frame, deg); the DVL file then holds ``C_b^d (v^b + w_ib^b x l)`` (the YAML ties
    #: both to ``dvl.*``).
    lever_arm_m: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    mounting_deg: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    #: Seed of the missions' plans and IMU errors (mission n uses the stream (seed, n)).
    seed: int = 0
    imu_errors: IMUErrorConfig = field(default_factory=IMUErrorConfig)
    #: The DVL's recorded beams (null: it records its velocity only, as A-KIT's DVL files).
    beams: Optional[SimBeamsConfig] = None


#: Mission start area: off Haifa, where the Snapir trials took place (A-KIT GT).
START_LAT_DEG, START_LON_DEG = 32.86, 34.92
#: Mission envelope of the A-KIT trajectories (GT depth 0-35 m).
DEPTH_RANGE_M = (5.0, 30.0)
#: Straight and level lead-in before the first manoeuvre [s].
LEAD_IN_S = 10.0
#: Mean turn rate range [deg/s], pitch during a depth change [deg], its ramp time [s].
TURN_RATE_DPS = (2.0, 5.0)
DIVE_PITCH_DEG = (4.0, 10.0)
PITCH_RAMP_S = 6.0
#: Longitudinal acceleration range for speed changes [m/s^2].
SPEED_ACCEL = (0.02, 0.06)
#: Bank per unit turn rate [rad per rad/s] and sway per unit turn rate [m/s per rad/s].
ROLL_PER_TURN_RATE = 0.5
SWAY_PER_TURN_RATE = -2.0
#: Slow crab (sway) and heave oscillations: amplitude [m/s] and period [s].
SWAY_AMPLITUDE, HEAVE_AMPLITUDE, OSCILLATION_PERIOD_S = 0.05, 0.02, 80.0
#: Straight-leg duration between manoeuvres [s].
LEG_S = (8.0, 30.0)
#: How often the planner draws each manoeuvre (relative weights, in ``MANOEUVRES`` order:
#: turn, speed, depth).
MANOEUVRE_WEIGHTS = dict(zip(MANOEUVRES, (0.5, 0.25, 0.25)))
#: Hex digits of a simulated mission set's folder name (``config_key``), and the keys left out of
#: it at the value that reproduces the missions simulated before them.
SIM_KEY_LENGTH = 10
NEUTRAL = {"straight": [], "dvl_time_offset_s": 0.0, "beams": None}


@dataclass
class Step:
    """One smooth step of ``delta`` over [t0, t0 + duration]."""

    t0: float
    duration: float
    delta: float


def smooth_steps(t: np.ndarray, base: float, steps: list[Step]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, first and second time derivative of ``base + sum_j delta_j S((t - t0_j) / T_j)`` at
    times t (increasing). A step over before t[0] adds its whole delta (S(1) = 1), one after t[-1]
    nothing, so that a chunk of a long mission costs its own steps only."""
    for s in steps:
        if s.t0 + s.duration < t[0]:
            base = base + s.delta * (1.0 - np.sin(2 * np.pi) / (2 * np.pi))
    x0, x1, x2 = np.full_like(t, base), np.zeros_like(t), np.zeros_like(t)
    for s in (s for s in steps if t[0] <= s.t0 + s.duration and s.t0 <= t[-1]):
        x = np.clip((t - s.t0) / s.duration, 0.0, 1.0)
        inside = (x > 0.0) & (x < 1.0)
        x0 += s.delta * (x - np.sin(2 * np.pi * x) / (2 * np.pi))
        x1 += np.where(inside, s.delta / s.duration * (1.0 - np.cos(2 * np.pi * x)), 0.0)
        x2 += np.where(inside, s.delta / s.duration**2 * 2 * np.pi * np.sin(2 * np.pi * x), 0.0)
    return x0, x1, x2


@dataclass
class Mission:
    """The manoeuvre plan of one trajectory."""

    lat0: float
    lon0: float
    h0: float
    yaw0: float
    speed0: float
    yaw: list[Step]  # heading changes (turns)
    pitch: list[Step]  # pitch bumps (depth changes)
    speed: list[Step]
    phase: tuple[float, float]

    def kinematics(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """Euler angles and rates, body velocity and its derivative at times t, (len(t), 3) each."""
        psi, dpsi, ddpsi = smooth_steps(t, self.yaw0, self.yaw)
        th, dth, _ = smooth_steps(t, 0.0, self.pitch)
        u, du, _ = smooth_steps(t, self.speed0, self.speed)
        phi, dphi = ROLL_PER_TURN_RATE * dpsi, ROLL_PER_TURN_RATE * ddpsi
        w = 2 * np.pi / OSCILLATION_PERIOD_S
        sway = SWAY_PER_TURN_RATE * dpsi + SWAY_AMPLITUDE * np.sin(w * t + self.phase[0])
        dsway = SWAY_PER_TURN_RATE * ddpsi + SWAY_AMPLITUDE * w * np.cos(w * t + self.phase[0])
        heave = HEAVE_AMPLITUDE * np.sin(w * t + self.phase[1])
        dheave = HEAVE_AMPLITUDE * w * np.cos(w * t + self.phase[1])
        return {
            "euler": np.stack([phi, th, psi], -1),
            "euler_rate": np.stack([dphi, dth, dpsi], -1),
            "v_body": np.stack([u, sway, heave], -1),
            "a_body": np.stack([du, dsway, dheave], -1),
        }


def plan_mission(cfg: SimConfig, rng: np.random.Generator) -> Mission:
    """Draw turns, speed and depth changes between straight legs until the mission time is used up."""
    u = rng.uniform(cfg.speed_min, cfg.speed_max)
    depth = rng.uniform(*DEPTH_RANGE_M)
    mission = Mission(np.deg2rad(START_LAT_DEG + rng.uniform(-0.01, 0.01)),
                      np.deg2rad(START_LON_DEG + rng.uniform(-0.01, 0.01)),
                      -depth, rng.uniform(-np.pi, np.pi), u, [], [], [],
                      (rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)))
    if not cfg.manoeuvres:
        return mission
    kinds = [k for k in MANOEUVRE_WEIGHTS if k in cfg.manoeuvres]
    weights = np.array([MANOEUVRE_WEIGHTS[k] for k in kinds])
    t = LEAD_IN_S
    while True:
        kind = rng.choice(kinds, p=weights / weights.sum())
        if kind == "turn":
            delta = np.deg2rad(rng.uniform(30.0, 180.0)) * rng.choice([-1.0, 1.0])
            duration = abs(delta) / np.deg2rad(rng.uniform(*TURN_RATE_DPS))
            steps, new_u, new_depth = {"yaw": [Step(t, duration, delta)]}, u, depth
        elif kind == "speed":
            new_u, new_depth = rng.uniform(cfg.speed_min, cfg.speed_max), depth
            duration = max(5.0, abs(new_u - u) / rng.uniform(*SPEED_ACCEL))
            steps = {"speed": [Step(t, duration, new_u - u)]}
        else:
            new_u, new_depth = u, rng.uniform(*DEPTH_RANGE_M)
            theta = np.deg2rad(rng.uniform(*DIVE_PITCH_DEG)) * np.sign(depth - new_depth)  # nose up climbs
            hold = max(0.0, abs(new_depth - depth) / (u * np.sin(abs(theta))) - PITCH_RAMP_S)
            duration = 2 * PITCH_RAMP_S + hold
            steps = {"pitch": [Step(t, PITCH_RAMP_S, theta), Step(t + PITCH_RAMP_S + hold, PITCH_RAMP_S, -theta)]}
        if t + duration >= cfg.duration_s:
            return mission
        for channel, new in steps.items():
            getattr(mission, channel).extend(new)
        u, depth = new_u, new_depth
        t += duration + rng.uniform(*LEG_S)


def navigation_truth(mission: Mission, t: np.ndarray, origins: tuple[np.ndarray, np.ndarray] | None = None
                     ) -> dict[str, np.ndarray]:
    """True attitude, NED velocity, position, specific force and angular rate at times t.

    Position is integrated from v^n by the trapezoidal rule on ``t`` (two passes, so that the
    radii of curvature follow the position), each pass from its own position at t[0]
    (``origins``; default the mission's start): a chunk of a long mission continues the passes of
    the chunk before it, whose ends are ``pass_ends``.
    """
    k = mission.kinematics(t)
    C = euler_to_dcm(k["euler"])
    v_n = np.einsum("tij,tj->ti", C, k["v_body"])
    w_nb = euler_rates_to_body_rate(k["euler"], k["euler_rate"])
    dv_n = np.einsum("tij,tj->ti", C, k["a_body"] + np.cross(w_nb, k["v_body"]))
    start = np.array([mission.lat0, mission.lon0, mission.h0])
    origins = (start, start) if origins is None else origins
    lat, h = np.full_like(t, mission.lat0), np.full_like(t, mission.h0)
    ends = []
    for origin in origins:
        rate = earth.position_rate(lat, h, v_n)
        pos = origin + np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t)[:, None], 0)])
        lat, h = pos[:, 0], pos[:, 2]
        ends.append(pos[-1])
    w_ie = earth.earth_rate_ned(lat)
    w_en = earth.transport_rate_ned(lat, h, v_n)
    w_ib = w_nb + np.einsum("tji,tj->ti", C, w_ie + w_en)
    f_ib = np.einsum("tji,tj->ti", C, dv_n + np.cross(2 * w_ie + w_en, v_n) - earth.gravity_ned(lat, h))
    return {"euler": k["euler"], "v_ned": v_n, "v_body": k["v_body"], "pos": pos, "f_ib": f_ib, "w_ib": w_ib,
            "pass_ends": tuple(ends)}


def interval_mean(y: np.ndarray) -> np.ndarray:
    """Simpson's rule mean of y over each interval of a half-step grid: (2n + 1, 3) -> (n, 3)."""
    return (y[0:-1:2] + 4 * y[1::2] + y[2::2]) / 6.0


#: Seconds of IMU the simulator holds at once: a longer mission is simulated and written in chunks
#: of it, so that an 11-hour survey takes the memory of 10 minutes. A mission of A-KIT's 400 s is
#: one chunk.
CHUNK_S = 600.0


def imu_chunks(mission: Mission, cfg: SimConfig, rng: np.random.Generator
               ) -> Iterator[tuple[IMUData, np.ndarray, np.ndarray]]:
    """The mission's IMU in chunks of CHUNK_S (the last one shorter): each the samples' times,
    specific force and rate (the mean over each sample's interval, Simpson's rule on a half-step
    grid, with the errors of ``cfg.imu_errors``; the biases drawn with the first chunk), and the
    half-step grid's times and positions (to place GT on). One chunk draws its noise as the whole
    mission did before chunks."""
    n = int(round(cfg.duration_s * cfg.imu_rate_hz))
    per_chunk = int(round(CHUNK_S * cfg.imu_rate_hz))
    e, rate = cfg.imu_errors, cfg.imu_rate_hz
    origins, biases = None, None
    for k0 in range(0, n, per_chunk):
        k = min(per_chunk, n - k0)
        t_half = (2 * k0 + np.arange(2 * k + 1)) * (0.5 / cfg.imu_rate_hz)
        truth = navigation_truth(mission, t_half, origins)
        origins = truth["pass_ends"]
        acc, gyro = interval_mean(truth["f_ib"]), interval_mean(truth["w_ib"])
        if e.enabled:  # a constant bias and white noise, drawn as acc's bias, acc's noise, gyro's bias, gyro's noise
            acc_bias = e.accel_bias_ug * UG * rng.standard_normal(3) if biases is None else biases[0]
            acc_noise = e.accel_vrw_ug_rthz * UG * np.sqrt(rate) * rng.standard_normal((k, 3))
            gyro_bias = e.gyro_bias_dph * DEG_PER_HOUR * rng.standard_normal(3) if biases is None else biases[1]
            gyro_noise = e.gyro_arw_dpsh * DEG_PER_SQRT_HOUR * np.sqrt(rate) * rng.standard_normal((k, 3))
            biases = acc_bias, gyro_bias
            acc, gyro = acc + (acc_bias + acc_noise), gyro + (gyro_bias + gyro_noise)
        if e.quantization > 0:
            acc, gyro = np.round(acc / e.quantization) * e.quantization, np.round(gyro / e.quantization) * e.quantization
        yield IMUData(t=t_half[2::2], acc=acc, gyro=gyro), t_half, truth["pos"]


def simulate_chunks(number: int, cfg: SimConfig) -> tuple[Iterator[IMUData], Callable[[], tuple[GroundTruth, DVLData]]]:
    """Trajectory ``number`` as it is made in chunks: an iterator over its IMU chunks
    (``imu_chunks``), and a function that gives its GT and DVL once the iterator is spent (GT's
    positions come from the IMU's grid). Seeded by ``(cfg.seed, number)``; one straight leg when
    ``number`` is in ``cfg.straight``."""
    rng = np.random.default_rng([cfg.seed, number])
    mission = plan_mission(replace(cfg, manoeuvres=[]) if number in cfg.straight else cfg, rng)
    samples = cfg.gt_samples if cfg.gt_samples is not None else int(round(cfg.duration_s))
    t_gt = np.linspace(0.0, cfg.duration_s, samples)
    pos = np.full((samples, 3), np.nan)

    def imu() -> Iterator[IMUData]:
        for chunk, t_half, p in imu_chunks(mission, cfg, rng):
            later = t_gt >= t_half[0]  # each chunk places GT from its start on; the next one overwrites its own
            pos[later] = np.stack([np.interp(t_gt[later], t_half, p[:, i]) for i in range(3)], -1)
            yield chunk

    def gt_and_dvl() -> tuple[GroundTruth, DVLData]:
        exact = navigation_truth(mission, t_gt)  # analytic attitude and velocity at the GT epochs
        euler = exact["euler"].copy()
        euler[:, 2] = wrap_angle(euler[:, 2])
        measured = navigation_truth(mission, t_gt + cfg.dvl_time_offset_s) if cfg.dvl_time_offset_s else exact
        v_dvl = velocity_at_dvl(measured["v_body"], measured["w_ib"], cfg.lever_arm_m, mounting_dcm(cfg.mounting_deg))
        v_dvl = v_dvl + cfg.dvl_noise_std * rng.standard_normal((samples, 3))
        beams = None
        if cfg.beams is not None:  # eq. (7) on the recorded velocity, its noise the mission's own stream
            b = cfg.beams
            beams = simulate_beams(v_dvl, b.bias, b.scale_factor, b.noise_std, rng,
                                   beam_matrix(b.beam_pitch_deg, b.beam_unit_vectors))
        return (GroundTruth(t=t_gt, lat=pos[:, 0], lon=pos[:, 1], alt=pos[:, 2], v_ned=exact["v_ned"], euler=euler),
                DVLData(t=t_gt, v=v_dvl, beams=beams))

    return imu(), gt_and_dvl


def simulate_trajectory(number: int, cfg: SimConfig) -> Trajectory:
    """Simulate trajectory ``number`` in memory (``simulate_chunks``, its IMU chunks joined)."""
    chunks, rest = simulate_chunks(number, cfg)
    parts = list(chunks)
    imu = parts[0] if len(parts) == 1 else IMUData(t=np.concatenate([c.t for c in parts]),
                                                   acc=np.concatenate([c.acc for c in parts]),
                                                   gyro=np.concatenate([c.gyro for c in parts]))
    gt, dvl = rest()
    return Trajectory(number=number, imu=imu, gt=gt, dvl=dvl)


def config_key(cfg: SimConfig) -> str:
    """Short hash of the simulator config: the cache folder name of its missions (``straight``
    only when set, so that the missions simulated before it keep their folder)."""
    return digest({k: v for k, v in asdict(cfg).items() if not (k in NEUTRAL and v == NEUTRAL[k])}, SIM_KEY_LENGTH)


def simulate_missions(base: Path | str, cfg: SimConfig) -> Path:
    """Write ``cfg.n_trajectories`` missions under ``base/sim-<key>`` unless already there, each
    IMU file a chunk at a time (``simulate_chunks``, ``akit.write_trajectory``).

    Written to a temporary folder first and renamed, so an interrupted run leaves no half set
    and parallel jobs asking for the same missions each get a whole one (the first rename wins).
    """
    root = Path(base) / f"sim-{config_key(cfg)}"
    if root.is_dir():
        return root
    Path(base).mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=base, prefix=".sim-"))
    try:
        for n in range(1, cfg.n_trajectories + 1):
            write_chunked(tmp, n, *simulate_chunks(n, cfg))
        (tmp / "sim_config.json").write_text(json.dumps(asdict(cfg), indent=2))
        try:
            tmp.rename(root)
        except OSError:
            if not root.is_dir():  # not a lost race with a parallel job: a real failure
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return root
