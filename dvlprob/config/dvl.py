"""The ``dvl`` group: beam geometry, eq. (eqn:7)'s beam error model, the missing beams, the
installation (lever arm, mounting) and the DVL error scenarios (``dvlprob.dvl``), and its check."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, List, Optional

from dvlprob.config.rules import at_least, check_beam_pitch
from dvlprob.core import DVL_RANGE_MPS
from dvlprob.dvl import DEFAULT_BEAM_PITCH_DEG, N_BEAMS, beam_matrix


@dataclass
class DVLConfig:
    """Beam geometry and the beam error model of eq. (eqn:7) (``dvlprob.dvl``)."""

    #: Angle of each beam from the DVL's vertical axis [deg] (Janus "x" pattern, eq. (eqn:4)).
    beam_pitch_deg: float = DEFAULT_BEAM_PITCH_DEG
    #: A recorded DVL's own beam unit vectors in its frame (FRD), one row per beam in the log's beam
    #: order (4 x 3); null: the Janus "x" of ``beam_pitch_deg``. ``data=log`` takes the vehicle
    #: file's (``dvlprob.data.logfolder``); every beam matrix of a run is this one (``dvl.beam_matrix``).
    beam_unit_vectors: Optional[List[Any]] = None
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
    #: A DVL sample faster than this [m/s] is a missing ping: the Workhorse Navigator's velocity
    #: range (``dvlprob.core.DVL_RANGE_MPS``), and its bad-velocity marker, -32.768 m/s, lies
    #: beyond it.
    max_speed_mps: float = DVL_RANGE_MPS
    #: A clock offset [s] added to every trajectory's (``data.dvl_time_offsets``): a vehicle's
    #: installation value, as a DVL's latency is in its manual.
    time_offset_s: float = 0.0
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
    #: The simulated DVL's true clock offset [s] (``data=sim``: its sample stamped t is the velocity
    #: at t + d; the oracle and the floor are told it).
    true_time_offset_s: float = 0.0


def check(dvl: DVLConfig) -> None:
    """Vectors of the wrong length, values out of range, beams that do not exist: a ValueError
    that names the key."""
    for key, value, size in (("dvl.true_mounting_deg", dvl.true_mounting_deg, 3), ("dvl.beam_scale", dvl.beam_scale, 4),
                             ("dvl.mounting_deg", dvl.mounting_deg, 3), ("dvl.lever_arm_m", dvl.lever_arm_m, 3)):
        if value is not None and len(value) != size:
            raise ValueError(f"{key} must have {size} values, got {list(value)}")
    check_beam_pitch("dvl.beam_pitch_deg", dvl.beam_pitch_deg)
    beam_matrix(dvl.beam_pitch_deg, dvl.beam_unit_vectors)  # a ValueError naming dvl.beam_unit_vectors
    at_least("dvl.max_speed_mps", dvl.max_speed_mps, 0.0, strict=True)
    at_least("dvl.noise_std", dvl.noise_std, 0.0)
    if not all(k > -1 for k in dvl.beam_scale):
        raise ValueError(f"dvl.beam_scale: each beam's scale error must be > -1, got {list(dvl.beam_scale)}")
    at_least("dvl.noise_speed_coeff", dvl.noise_speed_coeff, 0.0)
    if not 0.0 <= dvl.missing_beam_prob < 1.0:
        raise ValueError(f"dvl.missing_beam_prob must lie in [0, 1) (at 1 no beam is ever received), "
                         f"got {dvl.missing_beam_prob}")
    if not all(1 <= b <= N_BEAMS for b in dvl.dead_beams) or len(set(dvl.dead_beams)) != len(dvl.dead_beams):
        raise ValueError(f"dvl.dead_beams must be distinct beam numbers 1-{N_BEAMS}, got {list(dvl.dead_beams)}")
    if len(dvl.dead_beams) == N_BEAMS:
        raise ValueError(f"dvl.dead_beams={list(dvl.dead_beams)}: every beam dead, no ping holds a beam")
    for outage in dvl.outages:
        if len(outage) != 2 or not outage[1] > 0:
            raise ValueError(f"dvl.outages: each outage is [start_s, duration_s > 0], got {list(outage)}")


def check_outages(outages: list, spans: dict[int, tuple[float, float]]) -> None:
    """Each ``dvl.outages`` window ``[start_s, duration_s]`` (from a trajectory's start) against the
    trajectories' DVL spans ``{n: (t0, t1)}`` [s]: a window that misses a trajectory is a
    ValueError (a silent no-op otherwise), as is one that covers all of it."""
    for start, duration in outages:
        for n, (t0, t1) in spans.items():
            length = t1 - t0
            if start >= length or start + duration <= 0:
                raise ValueError(f"dvl.outages: [{start:g}, {duration:g}] lies outside trajectory {n} (0-{length:.0f} s)")
            if start <= 0 and start + duration >= length:
                raise ValueError(f"dvl.outages: [{start:g}, {duration:g}] covers all of trajectory {n} (0-{length:.0f} s): "
                                 "no ping would hold a beam")
