"""The ``data`` group: where trajectories come from (A-KIT or the simulator), how they are split,
the regression target and the self-supervised labels, and its check."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, List, Optional

from omegaconf import MISSING

from dvlprob.config.ekf import AIDS, DVL_STATES
from dvlprob.data.sim import MANOEUVRES, SimConfig
from dvlprob.data.trajectory import VelocityTruth
from dvlprob.config.rules import at_least, names, one_of

#: A-KIT split used by the paper: train on trajectories 1-11, test on 12 and 13.
PAPER_TRAIN = list(range(1, 12))
PAPER_TEST = [12, 13]
#: Where the self-supervised labels come from (``data.labels.source``).
LABEL_SOURCES = ("smoother", "gt")
#: Where each trajectory's DVL clock offset comes from (``data.dvl_time_offsets``) and the DVL's
#: lever arm (``data.installation``; ``dvlprob.calibration.installation``).
TIME_OFFSET_SOURCES = ("none", "gt", "imu")
INSTALLATIONS = ("configured", "calibrated")
#: GT's velocity as recorded or on its track (``data.gt_velocity``).
GT_VELOCITIES = ("recorded", "track")
#: What per-ping scores are judged against (``data.reference``).
REFERENCES = ("dvl", "gt")
#: Which beams the estimators see (``data.beams``): eq. (eqn:7) on the truth velocity, or the DVL's own.
BEAM_SOURCES = ("synthesized", "recorded")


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
    #: listed here (on purpose), by number or a log's mission name (typed Any, as ``data.train``).
    include_flagged: List[Any] = field(default_factory=list)


@dataclass
class DataConfig:
    """Where trajectories come from and how they are split (``dvlprob.data``)."""

    #: ``akit`` or ``sim`` (the option's name, for reports).
    name: str = MISSING
    #: A-KIT root (upstream layout); for the simulator, the cache folder it writes into.
    root: str = MISSING
    #: Trajectory numbers to train on and to test on (the paper: 1-11 and 12, 13); a log folder's
    #: missions by number or by name (typed Any: OmegaConf has no int-or-str list).
    train: List[Any] = field(default_factory=lambda: list(PAPER_TRAIN))
    test: List[Any] = field(default_factory=lambda: list(PAPER_TEST))
    #: The beams estimators train and predict on: ``synthesized`` (eq. (eqn:7) and the DVL error
    #: scenario on the truth velocity, ``dvlprob.beams``) or ``recorded`` (the log's own beam
    #: velocities, invalid beams missing, at ``dvl.beam_unit_vectors``; no simulated error).
    beams: str = "synthesized"
    #: Where a mission without GT and without a position fix starts: latitude, longitude [deg],
    #: altitude [m]; and its heading [deg] when its IMU reports no orientation (null: not given).
    start: Optional[List[float]] = None
    start_heading_deg: Optional[float] = None
    #: The regression target and velocity reference: ``dvl`` (the recorded DVL velocity, the
    #: paper's), ``gt`` (GT velocity in the body frame) or ``smoothed`` (beams and reference as
    #: ``dvl``, trained on the smoother's labels, ``labels``: no reference velocity needed).
    truth: VelocityTruth = VelocityTruth.dvl
    #: What per-ping scores (and the oracle's) are judged against: ``dvl`` (the reference of
    #: ``truth``; the recorded DVL velocity, the paper's) or ``gt`` (GT at the DVL's point in its
    #: configured frame when each sample measures, ``Trajectory.gt_at_dvl``: the recorded DVL's own
    #: error then counts as an error, and the corrected-DVL floor is scored beside the floor).
    reference: str = "dvl"
    #: GT's reference point relative to the IMU, body frame [m]: GT is moved to the IMU's point
    #: before anything uses it (a reference INS reports its own point, not the IMU's).
    gt_lever_arm_m: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    #: ``configured`` (``gt_lever_arm_m`` as given) or ``calibrated``: GT's point from ``python -m dvlprob
    #: calibrate`` on the training trajectories (eq. (1) sees the DVL against GT, ``dvl.lever_arm_m``
    #: minus GT's point; fitted jointly with the clock offsets unless ``dvl_time_offsets=none``;
    #: ``dvlprob.calibration.installation``).
    installation: str = "configured"
    #: GT's velocity ``recorded`` (as the file has it) or on its ``track``: per trajectory, its
    #: horizontal part scaled and turned to agree with GT's own positions (``GroundTruth.track_fit``;
    #: on A-KIT they disagree by -0.8% to +0.5% and -0.2 to +0.1 deg per trajectory, and the DVL
    #: against the track has one error on all of them; ``dvlprob.calibration.installation``).
    gt_velocity: str = "recorded"
    #: Each trajectory's DVL clock offset d (its sample stamped t measures at t + d; ``dvlprob.calibration.installation``):
    #: ``none`` (d = 0, one clock), ``gt`` (fitted against GT jointly with the installation,
    #: ``python -m dvlprob calibrate``: a data-preparation step like the IMU files' clock fix) or ``imu`` (from
    #: the DVL and the IMU alone, no GT: the filter's clock-offset state, iterated). ``dvl.time_offset_s``
    #: is added to each.
    dvl_time_offsets: str = "none"
    #: Nominal IMU and DVL rates [Hz], checked on load.
    imu_rate_hz: float = 100.0
    dvl_rate_hz: float = 1.0
    #: When set, missions are simulated into ``root/<config key>`` and read from there.
    sim: Optional[SimConfig] = None
    #: The training labels of ``truth: smoothed``.
    labels: LabelsConfig = field(default_factory=LabelsConfig)


def check(data: DataConfig, test_set: bool = True) -> None:
    """The split (``data.test`` only where it is used: ``test_set``), the rates, the labels' options
    and the simulator's: a ValueError naming the key."""
    for key in ("train", "test") if test_set else ("train",):
        if not getattr(data, key):
            raise ValueError(f"data.{key} is empty: name the trajectories to {key} on, e.g. data.{key}=[1,2]")
    overlap = set(data.train) & set(data.test)
    if overlap and test_set:
        raise ValueError(f"data.train and data.test share trajectories {sorted(overlap)}")
    at_least("data.imu_rate_hz", data.imu_rate_hz, 0.0, strict=True)
    at_least("data.dvl_rate_hz", data.dvl_rate_hz, 0.0, strict=True)
    one_of("data.dvl_time_offsets", data.dvl_time_offsets, TIME_OFFSET_SOURCES)
    one_of("data.installation", data.installation, INSTALLATIONS)
    one_of("data.reference", data.reference, REFERENCES)
    one_of("data.gt_velocity", data.gt_velocity, GT_VELOCITIES)
    one_of("data.beams", data.beams, BEAM_SOURCES)
    if data.start is not None and len(data.start) != 3:
        raise ValueError(f"data.start must be [lat_deg, lon_deg, alt_m], got {list(data.start)}")
    if len(data.gt_lever_arm_m) != 3:
        raise ValueError(f"data.gt_lever_arm_m must have 3 values, got {list(data.gt_lever_arm_m)}")
    one_of("data.labels.source", data.labels.source, LABEL_SOURCES)
    names("data.labels.aiding", data.labels.aiding, AIDS)
    names("data.labels.dvl_states", data.labels.dvl_states, DVL_STATES)
    if data.sim is not None:
        names("data.sim.manoeuvres", data.sim.manoeuvres, MANOEUVRES)
        for key in ("n_trajectories", "duration_s", "imu_rate_hz", "speed_min"):
            at_least(f"data.sim.{key}", getattr(data.sim, key), 0.0, strict=True)
        if data.sim.speed_max < data.sim.speed_min:
            raise ValueError(f"data.sim.speed_max ({data.sim.speed_max}) is below data.sim.speed_min ({data.sim.speed_min})")
