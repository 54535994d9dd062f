"""Structured configs (dataclasses) for the Hydra app: one per conf group, so a typo or a wrong
type in a YAML file or an override is an error before any work starts.

The YAML files under ``conf/`` hold the values; these classes hold the schema and defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

#: A-KIT split used by the paper: train on trajectories 1-11, test on 12 and 13.
PAPER_TRAIN = list(range(1, 12))
PAPER_TEST = [12, 13]
#: Teledyne RDI Workhorse Navigator velocity noise std [m/s], the manufacturer figure the paper
#: uses for LS's constant R (Fig. mes_cov).
DVL_MANUFACTURER_STD = 0.02
#: The EKF's measurement updates, its optional DVL error states and aiding sensors, and its
#: smoothers (``ekf.update``, ``ekf.dvl_states``, ``ekf.aiding``, ``ekf.smoother``).
EKF_UPDATES = ("velocity", "beams")
DVL_STATES = ("scale_factor", "misalignment", "beam_bias")
AIDS = ("depth", "position_fix")
SMOOTHERS = ("none", "rts")
#: Where the self-supervised labels come from (``data.labels.source``).
LABEL_SOURCES = ("smoother", "gt")


class VelocityTruth(str, Enum):
    """Which velocity is the regression target and the reference for velocity RMSE."""

    dvl = "dvl"  # the recorded DVL velocity (the paper's training pairs (beams, v^DVL))
    gt = "gt"  # GT velocity rotated into the body frame, C_n^b v^n
    # self-supervised: beams and test reference as ``dvl``; the training labels are the RTS-smoothed
    # velocity of the self-calibrating filter on each training trajectory (``dvlprob.labels``)
    smoothed = "smoothed"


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
    manoeuvres: List[str] = field(default_factory=lambda: ["turn", "speed", "depth"])
    #: Missions flown without manoeuvres whatever ``manoeuvres`` says: one straight leg at
    #: constant speed and depth, as a survey line (a test mission that does not observe the DVL).
    straight: List[int] = field(default_factory=list)
    #: Range of the mission's forward speeds [m/s] (A-KIT: 1-2.5).
    speed_min: float = 1.0
    speed_max: float = 2.5
    #: Recorded-DVL white noise std [m/s] on top of the true velocity (0: DVL file = truth).
    dvl_noise_std: float = 0.0
    #: Where the simulated DVL sits (body frame, m) and how it is turned (roll, pitch, yaw of
    #: its frame, deg); the DVL file then holds ``C_b^d (v^b + w_ib^b x l)`` (the YAML ties
    #: both to ``dvl.*``).
    lever_arm_m: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    mounting_deg: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    #: Seed of the missions' plans and IMU errors (mission n uses the stream (seed, n)).
    seed: int = 0
    imu_errors: IMUErrorConfig = field(default_factory=IMUErrorConfig)


@dataclass
class LabelsConfig:
    """Self-supervised training labels (``data.truth=smoothed``, ``dvlprob.labels``): per training
    trajectory, the RTS-smoothed velocity of LS with its honest R through the beam update, with
    DVL error states and the aiding a survey has in post-processing. GT gives only the start and
    the simulated aids (``ekf.depth_std_m``, ``ekf.fix_std_m``, ``ekf.fix_interval_s``)."""

    #: ``smoother`` (the labels of a deployment) or ``gt`` (GT at the DVL: the labels a perfect
    #: post-processing would give, the bound of any self-supervised label; a reference, not a
    #: deployment setting).
    source: str = "smoother"
    #: Aids of the post-processing: depth and a USBL-like fix every 10 s at 2 m by default.
    aiding: List[str] = field(default_factory=lambda: ["depth", "position_fix"])
    #: DVL error states the labelling filter estimates (``ekf.dvl_states`` names): ``ls_selfcal``'s
    #: scale factor and beam biases, and the misalignment (an uncalibrated install's first error).
    dvl_states: List[str] = field(default_factory=lambda: ["scale_factor", "misalignment", "beam_bias"])
    #: Training trajectories that ``check-data`` flags are left out of the labelled set unless
    #: listed here (on purpose).
    include_flagged: List[int] = field(default_factory=list)


@dataclass
class DataConfig:
    """Where trajectories come from and how they are split (``dvlprob.data``)."""

    #: ``akit`` or ``sim`` (the option's name, for reports).
    name: str = MISSING
    #: A-KIT root (upstream layout); for the simulator, the cache folder it writes into.
    root: str = MISSING
    #: Trajectory numbers to train on and to test on (the paper: 1-11 and 12, 13).
    train: List[int] = field(default_factory=lambda: list(PAPER_TRAIN))
    test: List[int] = field(default_factory=lambda: list(PAPER_TEST))
    #: The regression target and velocity reference: ``dvl`` (the recorded DVL velocity, the
    #: paper's), ``gt`` (GT velocity in the body frame) or ``smoothed`` (beams and reference as
    #: ``dvl``, trained on the smoother's labels, ``labels``: no reference velocity needed).
    truth: VelocityTruth = VelocityTruth.dvl
    #: Nominal IMU and DVL rates [Hz], checked on load.
    imu_rate_hz: float = 100.0
    dvl_rate_hz: float = 1.0
    #: When set, missions are simulated into ``root/<config key>`` and read from there.
    sim: Optional[SimConfig] = None
    #: The training labels of ``truth: smoothed``.
    labels: LabelsConfig = field(default_factory=LabelsConfig)


@dataclass
class DVLConfig:
    """Beam geometry and the beam error model of eq. (eqn:7) (``dvlprob.dvl``)."""

    #: Angle of each beam from the DVL's vertical axis [deg] (Janus "x" pattern, eq. (eqn:4)).
    beam_pitch_deg: float = 20.0
    #: Bias added to every beam [m/s].
    bias: float = 0.011
    #: Scale factor on every velocity axis [-].
    scale_factor: float = 0.0
    #: Beam white-noise std [m/s].
    noise_std: float = 0.02
    #: Name of the missing-beam scenario (``conf/dropout``), for reports.
    scenario: str = "none"
    #: Missing-beam scenarios, applied to the synthesised beams (NaN), seeded like the noise and
    #: identical across estimators: each beam of each ping missing independently with this
    #: probability; 1-based beams missing throughout; ``[start_s, duration_s]`` all-beam outages.
    missing_beam_prob: float = 0.0
    dead_beams: List[int] = field(default_factory=list)
    #: (typed Any: OmegaConf rejects the ints of ``dvl.outages=[[150,30]]`` in a List[List[float]];
    #: ``drop_beams`` checks each outage)
    outages: List[Any] = field(default_factory=list)
    #: DVL position relative to the IMU in the body frame [m] and the DVL frame's roll, pitch,
    #: yaw in the body frame [deg], used by both EKF updates and by the simulator. Zero until a
    #: value is shown to improve the filter on the data (``python -m dvlprob calibrate``).
    lever_arm_m: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    mounting_deg: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    #: Name of the DVL error scenario (``conf/dvl_error``), for reports.
    error: str = "eqn7"
    #: DVL error scenarios beyond eq. (eqn:7), simulated on the beams and unknown to every
    #: estimator but the oracle (``dvlprob.dvl.simulate_beams``): the DVL frame's true roll,
    #: pitch, yaw in the body frame [deg] (null: ``mounting_deg``, a calibrated install); a scale
    #: error per beam [-] (transducer beam-angle errors); the growth c of the beam noise std
    #: with the speed, ``noise_std + c |v|`` [m/s per m/s].
    true_mounting_deg: Optional[List[float]] = None
    beam_scale: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    noise_speed_coeff: float = 0.0


class LSCovariance(str, Enum):
    constant = "constant"  # r_std^2 I, the paper's choice for LS (Fig. mes_cov)
    propagated = "propagated"  # beam_noise_std^2 (T^T T)^-1, the LS error covariance of eq. (eqn:99)


@dataclass
class LSConfig:
    """Least squares, eq. (eqn:99), with the manufacturer's constant R by default."""

    #: The estimator (``estimator=<option>`` sets it; its option family for reports).
    name: str = "ls"
    #: ``constant`` (r_std^2 I, the paper's) or ``propagated`` (beam_noise_std^2 (T^T T)^-1).
    covariance: LSCovariance = LSCovariance.constant
    #: Std of the constant R [m/s] (the manufacturer's figure).
    r_std: float = DVL_MANUFACTURER_STD
    #: Beam noise std [m/s] of the propagated R (the YAML ties it to ``dvl.noise_std``).
    beam_noise_std: float = DVL_MANUFACTURER_STD


@dataclass
class EKFConfig:
    """INS/DVL error-state EKF (``dvlprob.nav.ekf``). Noise densities are those of a FOG
    navigation-grade IMU (Groves 2013, Tables 4.1-4.3); the gyro ARW default 0.01 deg/sqrt(h)
    also covers A-KIT's 1e-4 rad/s logging resolution (q / sqrt(12) * sqrt(0.01 s)). The bias
    random walks let the filter track slow bias changes. P0 reflects GT initialisation: the
    attitude std is the accuracy of the iXblue Phins/Delph reference (datasheet: roll/pitch
    0.01 deg, heading 0.01 deg x sec(latitude), so 0.02 deg rounded up)."""

    #: Off: per-ping scores only, no navigation.
    enabled: bool = True
    #: Accelerometer velocity random walk [ug/sqrt(Hz)] and gyro angle random walk [deg/sqrt(h)].
    accel_vrw_ug_rthz: float = 30.0
    gyro_arw_dpsh: float = 0.01
    #: Random-walk densities of the accelerometer [ug/sqrt(s)] and gyro [deg/h/sqrt(s)] biases.
    accel_bias_rw_ug_rts: float = 1.0
    gyro_bias_rw_dph_rts: float = 0.001
    #: Initial std of the velocity [m/s], attitude [deg] (roll, pitch, yaw), accelerometer bias
    #: [ug] and gyro bias [deg/h] errors.
    p0_velocity: float = 0.02
    p0_attitude_deg: List[float] = field(default_factory=lambda: [0.02, 0.02, 0.02])
    p0_accel_bias_ug: float = 100.0
    p0_gyro_bias_dph: float = 0.05
    #: Covariance propagation interval [s] (F held over it at the interval's mid attitude and mean
    #: specific force; the INS itself runs at the IMU rate). 1 s = one interval per 1 Hz DVL
    #: window: on A-KIT 12 and 13 every EKF RMSE equals the 0.1 s one's to 4 digits (final
    #: position to 1 mm), measured, for 20% less filter time.
    covariance_interval_s: float = 1.0
    #: Chi-square innovation gate probability, e.g. 0.999; null disables it.
    gate_probability: Optional[float] = None
    #: ``velocity`` (loosely coupled: the estimator's velocity) or ``beams`` (tightly coupled: one
    #: scalar update per received beam, for estimators with ``predict_beams``).
    update: str = "velocity"
    #: The motion constraint (``dvlprob.nav.measurements.MotionConstraint``: body lateral and
    #: vertical velocity ~ 0) on pings whose DVL update has fewer than 3 beams, so that what the
    #: beams leave unobserved does not drift like pure INS. Off: such pings propagate only.
    motion_constraint: bool = True
    #: Std [m/s] and correlation time [s] of the body velocity's y and z on the Snapir's training
    #: trajectories 1-11 (GT; ``python -m dvlprob calibrate data=akit`` prints them): RMS 0.234 /
    #: 0.051 m/s, tau 28.6 / 3.8 s (integral of the autocorrelation to its first zero).
    constraint_std_mps: List[float] = field(default_factory=lambda: [0.234, 0.051])
    constraint_time_s: List[float] = field(default_factory=lambda: [28.6, 3.8])
    #: DVL error states estimated online, closed loop, with both updates (``dvlprob.nav.states``):
    #: ``scale_factor`` (eq. (eqn:7)'s common s: a beam reads (1 + s) times the beam of the true
    #: velocity), ``misalignment`` (three small angles of the DVL frame against ``dvl.mounting_deg``),
    #: ``beam_bias`` (one per beam; needs ``ekf.update=beams``). Empty: the 12-state filter.
    dvl_states: List[str] = field(default_factory=list)
    #: Scale factor: P0 std 1% (the calibration experiment's largest s; a 15 m/s sound-speed error
    #: at 1500 m/s on a piston-transducer DVL) and random walk 3.3e-5 /sqrt(s) (sound speed moves
    #: ~3 m/s per deg C: a 1 deg C change over an hour is 0.2%/h, 0.002 / sqrt(3600 s)).
    p0_scale_factor: float = 0.01
    scale_factor_rw_rts: float = 3.3e-5
    #: Misalignment: P0 std 1 deg (the order of an uncalibrated DVL install; alignment is the
    #: principal error of Doppler navigation once heading is good, Kinsey & Whitcomb 2007, IEEE
    #: JOE 32(2)) and no random walk (a rigid mount) [deg, deg/sqrt(s)].
    p0_misalignment_deg: float = 1.0
    misalignment_rw_deg_rts: float = 0.0
    #: Beam bias: P0 std 0.02 m/s (about twice the paper's largest simulated beam bias, 0.011) and
    #: random walk 1e-5 m/s/sqrt(s) (a drift of 1e-3 m/s over 3 h) [m/s, m/s/sqrt(s)].
    p0_beam_bias_mps: float = 0.02
    beam_bias_rw_mps_rts: float = 1e-5
    #: Aiding sensors simulated from GT on their own seeded stream, the same for every estimator:
    #: ``depth`` (a pressure sensor at every DVL epoch) and ``position_fix`` (a USBL or surface
    #: GNSS fix of the horizontal position every ``fix_interval_s``). Either adds the three
    #: position error states (``p0_position_m`` each).
    aiding: List[str] = field(default_factory=list)
    #: Depth sensor white noise [m] (0.01% of full scale of a 500 m pressure sensor).
    depth_std_m: float = 0.05
    #: Position fix noise per horizontal axis [m] and interval [s]: a USBL at ~1 km slant range
    #: (about 0.2% of range) every 10 s.
    fix_std_m: float = 2.0
    fix_interval_s: float = 10.0
    #: Initial position error std per NED axis [m] (a GNSS fix at the surface start).
    p0_position_m: float = 1.0
    #: ``none`` or ``rts``: a fixed-interval Rauch-Tung-Striebel smoother after the forward pass
    #: (``dvlprob.nav.smoother``).
    smoother: str = "none"


@dataclass
class TrainerConfig:
    """The shared torch training loop (``dvlprob.estimators.training``)."""

    #: Adam's learning rate, betas and weight decay.
    lr: float = 0.1
    betas: List[float] = field(default_factory=lambda: [0.9, 0.999])
    weight_decay: float = 0.0
    #: Full-batch iterations (GP) or epochs (minibatch).
    iterations: int = 50
    #: Minibatch size; null = full batch.
    batch_size: Optional[int] = None
    #: Fraction of the training samples held out for validation (early stopping, BeamsNet's R).
    val_fraction: float = 0.0
    #: Early-stopping patience in epochs (needs val_fraction > 0); null = never stop early.
    patience: Optional[int] = None
    #: Seed of the initialisation, split and minibatch order (the YAML ties it to ``seed``).
    seed: int = 0


@dataclass
class GPConfig:
    """What every exact multitask GP here shares (``dvlprob.estimators.mogpr.gp``): the summed
    ARD kernels, the noise model, the training engine and loop, the prediction cache."""

    #: The summed kernel terms, each a ScaleKernel: ``rbf``, ``matern32`` (Matern nu = 3/2), ``rq``.
    kernels: List[str] = field(default_factory=lambda: ["rbf", "matern32", "rq"])
    #: One lengthscale per input dimension (automatic relevance determination).
    ard: bool = True
    #: Upper bound on every lengthscale in standardised input units (null: unbounded).
    max_lengthscale: Optional[float] = None
    #: ``shared`` (one sigma_n for all outputs) or ``per_task`` (gpytorch's default).
    noise: str = "per_task"
    #: ``exact``, ``sparse`` (inducing points: SGPR, or SVGP with minibatches of
    #: ``trainer.batch_size`` beyond memory), ``sgpr``/``svgp`` to force one, or ``auto`` (exact
    #: up to ``gp.EXACT_MAX_N`` training pings, sparse above; the choice is logged).
    inference: str = "auto"
    #: Inducing points of sparse inference, initialised by k-means on the training inputs.
    inducing: int = 512
    #: Exact inference with the fast exact path (``fast``) or plain gpytorch autograd (``gpytorch``).
    engine: str = "fast"
    #: Rank of the precomputed prediction cache; 0 = exact variance (O(n^2) per ping).
    cache_rank: int = 256
    #: Train on every k-th training ping (1 = all).
    subsample: int = 1
    #: Beam geometry (the YAML ties it to ``dvl.beam_pitch_deg``).
    beam_pitch_deg: float = 20.0
    trainer: TrainerConfig = field(default_factory=TrainerConfig)


@dataclass
class MOGPRConfig(GPConfig):
    """MOGPR (``dvlprob.estimators.mogpr``), the paper's inverse model beams -> velocity; the
    paper's settings by default: three ARD kernels, zero mean, Adam lr 0.1, betas (0.9, 0.999),
    50 iterations. ``max_lengthscale`` with ``mean: ls`` keeps the residual GP local, so off the
    data it returns to LS; ``beam_pitch_deg`` is used by the LS mean only."""

    #: The estimator (``estimator=<option>`` sets it; its option family for reports).
    name: str = "mogpr"
    #: ``zero`` (the paper) or ``ls``: the GP models the residual of the LS solution.
    mean: str = "zero"
    #: ``latent`` (the paper's cov(f*)) or ``predictive`` (latent + learned noise).
    covariance: str = "predictive"


@dataclass
class MOGPRSensorConfig(GPConfig):
    """MOGPRSensor (``dvlprob.estimators.mogpr_sensor``): the GP as the DVL's forward error
    model, velocity -> beam residual, inverted per ping by weighted Gauss-Newton. One noise
    level for the four beams by default (one transducer type; one factorisation per step)."""

    #: The estimator (``estimator=<option>`` sets it; its option family for reports).
    name: str = "mogpr_sensor"
    noise: str = "shared"
    #: The GP's linear mean: ``common`` (eq. (eqn:7): one scale factor and one bias for all beams,
    #: so the weights' estimation error is common-mode and a common bias error stays out of the
    #: horizontal velocity), ``mounting`` (the same and the DVL's three misalignment angles, for
    #: an uncalibrated install) or ``per_beam`` (each beam its own A_i, c_i); the GP learns the rest.
    linear_mean: str = "common"
    #: ``bic``: kernel terms and common linear-mean weights (scale factor, bias) the data do not
    #: support are dropped after training (``gp.select_terms``, ``cache.supported_weights``; exact
    #: and SGPR inference, SVGP keeps every term), so that a constant systematic error is not
    #: modelled as structure fitted to the beam noise, nor a scale factor of 0 as a noisy
    #: estimate; ``none`` keeps every term.
    term_selection: str = "bic"
    #: ``constant`` (one beam noise level) or ``speed`` (its std grows linearly with the speed,
    #: the profile fitted to the training residuals: where the DVL's noise grows with speed, an R
    #: that follows it).
    noise_model: str = "constant"
    #: Gauss-Newton stops when no ping's step exceeds ``gn_tolerance`` [m/s] or after
    #: ``gn_max_iterations``.
    gn_max_iterations: int = 10
    gn_tolerance: float = 1e-6


def _beamsnet_trainer() -> TrainerConfig:
    return TrainerConfig(lr=1e-3, iterations=300, batch_size=64, val_fraction=0.1, patience=30)


@dataclass
class BeamsNetConfig:
    """BeamsNet (``dvlprob.estimators.beamsnet``): ``v2`` (DVL only, the paper's comparison)
    or ``v1`` (IMU windows); trained with Adam on the MSE, early stopping on a validation split."""

    #: The estimator (``estimator=<option>`` sets it; its option family for reports).
    name: str = "beamsnet"
    #: ``v2`` (current + 3 past beams, the paper's comparison) or ``v1`` (IMU windows too).
    version: str = "v2"
    trainer: TrainerConfig = field(default_factory=_beamsnet_trainer)


@dataclass
class ErrorModelConfig:
    """How the filter treats the estimator's errors in time (``dvlprob.estimators.gauss_markov``):
    ``white`` (R_k as the estimator gives it) or ``gauss_markov`` (R_k inflated by the
    effective-sample factor of a first-order Gauss-Markov error identified by ``folds``-fold
    cross-validation over the training trajectories)."""

    #: ``white`` or ``gauss_markov``.
    name: str = "white"
    #: Groups of training trajectories for the cross-validated identification.
    folds: int = 3


@dataclass
class TrackingConfig:
    """MLflow tracking (``dvlprob.tracking``)."""

    #: Off: the run folder only, no MLflow run.
    enabled: bool = True
    #: MLflow tracking URI: a SQLite file, or a tracking server ``http://host:port``.
    uri: str = "sqlite:///runs/mlflow.db"
    #: Where a new experiment's artifacts go (a folder, for a file store).
    artifact_root: str = "runs/mlartifacts"
    #: MLflow experiment name (a sweep's experiment sets its own).
    experiment: str = "dvlprob"
    #: MLflow run name (null: the estimator and the job's overrides in a sweep, the estimator and
    #: its key settings in a single run).
    run_name: Optional[str] = None
    #: Seconds between a running job's heartbeats (its run's ``dvlprob.heartbeat`` tag).
    heartbeat_s: float = 30.0
    #: A RUNNING run whose heartbeat is older than this [s] (10 missed heartbeats), or whose
    #: process on this host is gone, was left by a killed job: the next job of its config marks
    #: it KILLED and computes it again.
    stale_after_s: float = 300.0


@dataclass
class Config:
    data: DataConfig = MISSING
    dvl: DVLConfig = field(default_factory=DVLConfig)
    estimator: Any = MISSING
    error_model: ErrorModelConfig = field(default_factory=ErrorModelConfig)
    ekf: EKFConfig = field(default_factory=EKFConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    #: Seed of the beam noise and missing beams (a stream per trajectory) and of training.
    seed: int = 0
    #: Trained models are cached here by the config that produced them (null: no cache).
    cache_dir: Optional[str] = "runs/cache"
    #: Print progress bars (tqdm); off when the CI environment variable is set.
    progress: bool = True
    #: Write the per-run PNGs (EKF errors, R trace) beside their CSVs; off for large sweeps,
    #: whose report draws its own figures from the CSVs.
    figures: bool = True


def validate(cfg: Config) -> None:
    """What the schema cannot say about a config: names out of their lists, a DVL state the
    update cannot observe, a negative std, a vector of the wrong length. A ValueError that names
    the key, raised before any data is loaded or model trained."""
    dvl, labels = cfg.dvl, cfg.data.labels
    for key, value, size in (("dvl.true_mounting_deg", dvl.true_mounting_deg, 3), ("dvl.beam_scale", dvl.beam_scale, 4),
                             ("dvl.mounting_deg", dvl.mounting_deg, 3), ("dvl.lever_arm_m", dvl.lever_arm_m, 3)):
        if value is not None and len(value) != size:
            raise ValueError(f"{key} must have {size} values, got {list(value)}")
    if not all(k > -1 for k in dvl.beam_scale):
        raise ValueError(f"dvl.beam_scale: each beam's scale error must be > -1, got {list(dvl.beam_scale)}")
    if not dvl.noise_speed_coeff >= 0:
        raise ValueError(f"dvl.noise_speed_coeff must be >= 0, got {dvl.noise_speed_coeff}")
    ekf = cfg.ekf
    for key, names, allowed in (("ekf.update", [ekf.update], EKF_UPDATES), ("ekf.dvl_states", ekf.dvl_states, DVL_STATES),
                                ("ekf.aiding", ekf.aiding, AIDS), ("ekf.smoother", [ekf.smoother], SMOOTHERS),
                                ("data.labels.source", [labels.source], LABEL_SOURCES),
                                ("data.labels.aiding", labels.aiding, AIDS),
                                ("data.labels.dvl_states", labels.dvl_states, DVL_STATES)):
        unknown = [n for n in names if n not in allowed]
        if unknown:
            raise ValueError(f"{key}: unknown {', '.join(map(repr, unknown))} (one of {', '.join(allowed)})")
        if len(set(names)) != len(names):
            raise ValueError(f"{key}: {list(names)} names one twice")
    if "beam_bias" in ekf.dvl_states and ekf.update != "beams":
        raise ValueError("ekf.dvl_states: beam_bias needs ekf.update=beams (the velocity update has no beams to "
                         f"bias), got ekf.update={ekf.update}")
    for key in ("p0_scale_factor", "scale_factor_rw_rts", "p0_misalignment_deg", "misalignment_rw_deg_rts",
                "p0_beam_bias_mps", "beam_bias_rw_mps_rts", "depth_std_m", "fix_std_m", "fix_interval_s",
                "p0_position_m", "p0_velocity", "p0_accel_bias_ug", "p0_gyro_bias_dph", "accel_vrw_ug_rthz",
                "gyro_arw_dpsh", "accel_bias_rw_ug_rts", "gyro_bias_rw_dph_rts"):
        value = getattr(ekf, key)
        if not value >= 0:
            raise ValueError(f"ekf.{key} must be >= 0, got {value}")
    positive = ["depth_std_m"] * ("depth" in ekf.aiding) + ["fix_std_m", "fix_interval_s"] * ("position_fix" in ekf.aiding)
    for key in positive:
        if not getattr(ekf, key) > 0:
            raise ValueError(f"ekf.{key} must be > 0 with ekf.aiding={list(ekf.aiding)}, got {getattr(ekf, key)}")


def register_configs() -> None:
    """Register the schemas: ``schema`` for the root, ``schema_<name>`` in the estimator group."""
    cs = ConfigStore.instance()
    cs.store(name="schema", node=Config)
    cs.store(group="estimator", name="schema_ls", node=LSConfig)
    cs.store(group="estimator", name="schema_mogpr", node=MOGPRConfig)
    cs.store(group="estimator", name="schema_mogpr_sensor", node=MOGPRSensorConfig)
    cs.store(group="estimator", name="schema_beamsnet", node=BeamsNetConfig)
