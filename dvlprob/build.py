"""Where a job's configuration becomes objects, once (lightning-hydra-template's ``train.py``:
instantiate, then pass objects on; botorch's ``construct_inputs``): ``job_parts(cfg)`` gives every
component of a run (the beams, the estimator, the installation fit, the labels, the filter setups
and the yardsticks), each made here from its groups. Everything below takes these objects, never
the root config; a filter variant (the yardsticks' without DVL states, the labels' with beams and
aiding) is ``filter_setup`` with the keys it changes as arguments."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from hydra.errors import InstantiationException
from hydra.utils import instantiate

from dvlprob.beams import BeamSource
from dvlprob.calibration.checks import ChecksLeverArm
from dvlprob.calibration.installation import IMUOffsetFit, InstallationFit
from dvlprob.data.trajectory import mission_key
from dvlprob.config import Config, DataConfig, DVLConfig, EKFConfig, IMUConfig, LSCovariance, NavConfig, VelocityTruth
from dvlprob.dvl import BeamError, MissingBeams, beam_matrix, mounting_dcm, relative_mounting
from dvlprob.estimators import Estimator
from dvlprob.estimators.gauss_markov import GaussMarkovR
from dvlprob.estimators.ls import LeastSquares
from dvlprob.labels import Labeller
from dvlprob.nav.aiding import AidingSensors
from dvlprob.nav.checks import SampleLimits
from dvlprob.nav.measurements import DVLMount
from dvlprob.nav.mission import FilterSetup, Start
from dvlprob.nav.states import SIZES, StateLayout, block
from dvlprob.run.scores import Scoring
from dvlprob.units import DEG_PER_HOUR, DEG_PER_SQRT_HOUR, G0, UG


def state_layout(ekf: EKFConfig) -> StateLayout:
    """The core 12 states, then position (with any aiding) and the DVL states of ``ekf``, with
    their P0 std and noise densities in SI (``dvlprob.nav.states``)."""
    blocks = [block("v", ekf.p0_velocity, ekf.accel_vrw_ug_rthz * UG),
              block("psi", np.deg2rad(ekf.p0_attitude_deg), ekf.gyro_arw_dpsh * DEG_PER_SQRT_HOUR),
              block("b_a", ekf.p0_accel_bias_ug * UG, ekf.accel_bias_rw_ug_rts * UG),
              block("b_g", ekf.p0_gyro_bias_dph * DEG_PER_HOUR, ekf.gyro_bias_rw_dph_rts * DEG_PER_HOUR)]
    if ekf.aiding:
        blocks.append(block("p", ekf.p0_position_m, 0.0))
    dvl = {"scale_factor": (ekf.p0_scale_factor, ekf.scale_factor_rw_rts),
           "misalignment": (np.deg2rad(ekf.p0_misalignment_deg), np.deg2rad(ekf.misalignment_rw_deg_rts)),
           "beam_bias": (ekf.p0_beam_bias_mps, ekf.beam_bias_rw_mps_rts),
           "time_offset": (ekf.p0_time_offset_s, ekf.time_offset_rw_s_rts)}
    blocks += [block(name, *dvl[name]) for name in SIZES if name in ekf.dvl_states]
    return StateLayout(tuple(blocks))


def sample_limits(imu: IMUConfig, dvl: DVLConfig) -> SampleLimits:
    """The sensors' ranges at the navigator's door: the ``imu`` group's full scale and
    ``dvl.max_speed_mps``."""
    return SampleLimits(imu.accel_range_g * G0, float(np.deg2rad(imu.gyro_range_dps)), dvl.max_speed_mps)


def filter_setup(ekf: EKFConfig, nav: NavConfig | None = None, limits: SampleLimits | None = None,
                 **variant: Any) -> FilterSetup:
    """The navigation run of the ``ekf`` group (the smoother's lag from ``nav``; the sensors'
    ranges ``limits``, default ``SampleLimits()``), with the keys of ``variant`` (``EKFConfig``'s
    fields) changed: ``filter_setup(cfg.ekf, dvl_states=[])``."""
    ekf = dataclasses.replace(ekf, **variant) if variant else ekf
    constraint = ((tuple(ekf.constraint_std_mps), tuple(ekf.constraint_time_s)) if ekf.motion_constraint else None)
    return FilterSetup(layout=state_layout(ekf), covariance_interval_s=ekf.covariance_interval_s,
                       gate_probability=ekf.gate_probability, constraint=constraint,
                       aiding=AidingSensors(tuple(ekf.aiding), ekf.depth_std_m, ekf.fix_std_m, ekf.fix_interval_s),
                       smoother=ekf.smoother == "rts", smoother_lag_s=None if nav is None else nav.smoother_lag_s,
                       limits=SampleLimits() if limits is None else limits)


def dvl_mount(dvl: DVLConfig) -> DVLMount:
    """The configured installation: ``dvl.lever_arm_m`` and ``dvl.mounting_deg`` (roll, pitch,
    yaw of the DVL frame in the body frame)."""
    return DVLMount(np.asarray(dvl.lever_arm_m, dtype=float), mounting_dcm(dvl.mounting_deg))


def dvl_beam_matrix(dvl: DVLConfig) -> np.ndarray:
    """The run's one beam geometry T (4, 3): ``dvl.beam_unit_vectors``, else the Janus "x" at
    ``dvl.beam_pitch_deg``."""
    return beam_matrix(dvl.beam_pitch_deg, dvl.beam_unit_vectors)


def beam_error(dvl: DVLConfig) -> BeamError:
    """The beams' error of the ``dvl`` group: eq. (eqn:7)'s bias, scale factor and noise, and the
    scenarios beyond it (the true mounting against ``dvl.mounting_deg``, per-beam scale,
    speed-dependent noise)."""
    true = dvl.mounting_deg if dvl.true_mounting_deg is None else dvl.true_mounting_deg
    return BeamError(dvl.bias, dvl.scale_factor, dvl.noise_std, dvl_beam_matrix(dvl),
                     relative_mounting(true, dvl.mounting_deg), np.asarray(dvl.beam_scale, dtype=float),
                     float(dvl.noise_speed_coeff))


def beam_source(cfg: Config) -> BeamSource:
    """The beams of ``data.truth`` and ``data.beams`` with the ``dvl`` group's error and missing
    beams, seeded by ``seed``."""
    d = cfg.dvl
    missing = MissingBeams(d.missing_beam_prob, tuple(d.dead_beams), tuple(tuple(o) for o in d.outages))
    return BeamSource(VelocityTruth(cfg.data.truth), beam_error(d), missing, cfg.seed,
                      recorded=cfg.data.beams == "recorded", root=str(cfg.data.root))


def start(data: DataConfig, mount: DVLMount) -> Start:
    """Where a mission without GT starts: ``data.start``, ``data.start_heading_deg``, the mount's C_b^d."""
    return Start(None if data.start is None else tuple(data.start), data.start_heading_deg, mount.C_bd)


def checks_lever_arm(cfg: Config) -> ChecksLeverArm:
    """The data checks' lever arm (``dvl.lever_arm_m``, ``data.installation``, ``data.dvl_time_offsets``)."""
    return ChecksLeverArm(np.asarray(cfg.dvl.lever_arm_m, dtype=float), cfg.data.installation == "calibrated",
                          cfg.cache_dir, cfg.data.dvl_time_offsets != "none")


def labeller(cfg: Config) -> Labeller:
    """The labels of ``data.labels``: their filter (the ``ekf`` group with the beam update, the
    labels' DVL states and aiding, RTS), LS with its honest R as the sensor."""
    mount, labels = dvl_mount(cfg.dvl), cfg.data.labels
    setup = filter_setup(cfg.ekf, update="beams", dvl_states=list(labels.dvl_states), aiding=list(labels.aiding),
                         smoother="rts")
    sensor = LeastSquares(covariance=LSCovariance.propagated, beam_noise_std=cfg.dvl.noise_std,
                          beam_pitch_deg=cfg.dvl.beam_pitch_deg, beam_unit_vectors=cfg.dvl.beam_unit_vectors)
    return Labeller(labels.source, mount, dvl_beam_matrix(cfg.dvl), setup, sensor, checks_lever_arm(cfg),
                    start(cfg.data, mount), tuple(mission_key(n) for n in labels.include_flagged), cfg.seed)


def installation_fit(cfg: Config) -> InstallationFit:
    """The installation of ``data.installation``, ``data.gt_velocity``, ``data.dvl_time_offsets`` and
    ``data.gt_lever_arm_m`` with the ``dvl`` group's lever arm and ``dvl.time_offset_s``; the
    ``imu`` offsets navigated by the ``ekf`` group's filter with the velocity update, no DVL
    state, no aiding, RTS."""
    mount = dvl_mount(cfg.dvl)
    setup = filter_setup(cfg.ekf, update="velocity", dvl_states=[], aiding=[], smoother="rts")
    imu = IMUOffsetFit(mount, dvl_beam_matrix(cfg.dvl), cfg.dvl.noise_std, setup, start(cfg.data, mount))
    return InstallationFit(np.asarray(cfg.dvl.lever_arm_m, dtype=float), np.asarray(cfg.data.gt_lever_arm_m, dtype=float),
                           imu, cfg.data.dvl_time_offsets, float(cfg.dvl.time_offset_s),
                           cfg.data.installation == "calibrated", cfg.data.gt_velocity == "track", cfg.cache_dir)


def scoring(cfg: Config) -> Scoring:
    """How a run scores its test trajectories: its beams, filter (``ekf``, ``nav``) and yardsticks'
    filter (no DVL state), ``data.reference``, the simulator's truth of the DVL's clock."""
    mount = dvl_mount(cfg.dvl)
    limits = sample_limits(cfg.imu, cfg.dvl)
    return Scoring(beam_source(cfg), mount, dvl_beam_matrix(cfg.dvl), filter_setup(cfg.ekf, cfg.nav, limits),
                   filter_setup(cfg.ekf, cfg.nav, limits, dvl_states=[]), labeller(cfg),
                   np.asarray(cfg.dvl.lever_arm_m, dtype=float), cfg.ekf.enabled, cfg.ekf.update,
                   cfg.data.reference == "gt", start(cfg.data, mount), float(cfg.dvl.true_time_offset_s),
                   cfg.data.sim is not None, cfg.seed)


def build_estimator(cfg: Config) -> Estimator:
    """The configured ``estimator``, untrained: the class its YAML's ``_target_`` names, built
    from the YAML's keys, ``beam_pitch_deg`` and ``beam_unit_vectors`` when set (Hydra's
    ``instantiate``), with the ``error_model``'s treatment of its R_k. A constructor that refuses
    its keys is a ValueError that names the estimator's class."""
    def build() -> Estimator:
        geometry = {"beam_pitch_deg": cfg.dvl.beam_pitch_deg}
        if cfg.dvl.beam_unit_vectors is not None:  # a recorded DVL's own (data=log)
            geometry["beam_unit_vectors"] = cfg.dvl.beam_unit_vectors
        try:
            estimator = instantiate(cfg.estimator, **geometry, _convert_="all")
        except InstantiationException as e:
            raise ValueError(f"estimator: {e}".replace("\n", " ")) from e
        estimator.progress = cfg.progress
        return estimator

    if cfg.error_model.name == "gauss_markov":
        return GaussMarkovR(build, cfg.error_model.folds, 1.0 / cfg.data.dvl_rate_hz)
    return build()


@dataclass(frozen=True)
class JobParts:
    """A job's components (``job_parts``): the ``data`` group (``dvlprob.datasets`` reads it) and the
    DVL's speed limit [m/s]; the ``installation`` fit; the ``scoring`` (its beams, filters, labels
    and yardsticks); ``new_estimator`` (an untrained one per call); whether the training labels
    are the smoother's (``smoothed_labels``); the ``nav`` group (the replay's delay window); the
    cache folder and the progress bars' and figures' switches."""

    data: DataConfig
    max_speed_mps: float
    installation: InstallationFit
    scoring: Scoring
    new_estimator: Callable[[], Estimator]
    smoothed_labels: bool
    nav: NavConfig
    cache_dir: str | None
    progress: bool
    figures: bool


def job_parts(cfg: Config) -> JobParts:
    """Every component of the job of ``cfg``, made once."""
    return JobParts(cfg.data, cfg.dvl.max_speed_mps, installation_fit(cfg), scoring(cfg),
                    lambda: build_estimator(cfg), VelocityTruth(cfg.data.truth) is VelocityTruth.smoothed, cfg.nav,
                    cfg.cache_dir, cfg.progress, cfg.figures)


def run_name(cfg: Config, overrides: str | None) -> str:
    """What distinguishes a run: in a sweep the estimator and the job's overrides (Hydra's
    ``override_dirname``), in a single run the estimator and its key settings."""
    if cfg.tracking.run_name:
        return cfg.tracking.run_name
    if overrides:
        return f"{cfg.estimator['name']} {overrides}"
    extra = "".join(f" {k}={v}" for k, v in (("update", cfg.ekf.update), ("dvl_states", ",".join(cfg.ekf.dvl_states)),
                                             ("aiding", ",".join(cfg.ekf.aiding)), ("smoother", cfg.ekf.smoother))
                    if v and v not in ("velocity", "none"))
    return (f"{cfg.estimator['name']} {cfg.data.name} bias={cfg.dvl.bias:g} scale={cfg.dvl.scale_factor:g} "
            f"noise={cfg.dvl.noise_std:g} seed={cfg.seed}{extra}")
