"""The ``ekf`` group: the INS/DVL error-state EKF's noise, initial covariance, measurement
models, DVL states, aiding and smoother (``dvlprob.nav``), and its check."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional

from dvlprob.config.rules import at_least, names, one_of

#: The EKF's measurement updates, its optional DVL error states and aiding sensors, and its
#: smoothers (``ekf.update``, ``ekf.dvl_states``, ``ekf.aiding``, ``ekf.smoother``).
EKF_UPDATES = ("velocity", "beams")
DVL_STATES = ("scale_factor", "misalignment", "beam_bias", "time_offset")
AIDS = ("depth", "position_fix")
SMOOTHERS = ("none", "rts")
#: The EKF's keys that are a std, a density or an interval: >= 0.
NON_NEGATIVE = ("p0_scale_factor", "scale_factor_rw_rts", "p0_misalignment_deg", "misalignment_rw_deg_rts",
                "p0_beam_bias_mps", "beam_bias_rw_mps_rts", "p0_time_offset_s", "time_offset_rw_s_rts", "depth_std_m", "fix_std_m", "fix_interval_s",
                "p0_position_m", "p0_velocity", "p0_accel_bias_ug", "p0_gyro_bias_dph", "accel_vrw_ug_rthz",
                "gyro_arw_dpsh", "accel_bias_rw_ug_rts", "gyro_bias_rw_dph_rts")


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
    #: Chi-square innovation gate: a measurement whose normalised innovation squared exceeds the
    #: chi-square quantile of this probability (for its degrees of freedom) is rejected. 1 - 1e-6
    #: (30.7 for a velocity's 3): a consistent filter loses a good measurement once in 2,500
    #: trajectories of 400 epochs, and A-KIT's clean test trajectories none (0.9999 gates one epoch
    #: of 13, moving its v_N by 3%); a 1 m/s spike on the DVL is ~600. null disables it.
    gate_probability: Optional[float] = 0.999999
    #: ``velocity`` (loosely coupled: the estimator's velocity) or ``beams`` (tightly coupled: one
    #: scalar update per received beam, for estimators with ``predict_beams``).
    update: str = "velocity"
    #: The motion constraint (``dvlprob.nav.measurements.MotionConstraint``: body lateral and
    #: vertical velocity ~ 0) on pings whose DVL update has fewer than 3 beams, so that what the
    #: beams leave unobserved does not drift like pure INS. Off: such pings propagate only.
    motion_constraint: bool = True
    #: Std [m/s] and correlation time [s] of the body velocity's y and z on the Snapir's training
    #: trajectories 1-11, GT's velocity as recorded (``python -m dvlprob calibrate data=akit
    #: data.gt_velocity=recorded`` prints them): RMS 0.234 / 0.051 m/s, tau 28.6 / 3.8 s (integral of
    #: the autocorrelation to its first zero); with GT on its track (data=akit's default) 0.234 /
    #: 0.050 m/s, 28.7 / 0.8 s (docs/data.md), which these defaults do not follow.
    constraint_std_mps: List[float] = field(default_factory=lambda: [0.234, 0.051])
    constraint_time_s: List[float] = field(default_factory=lambda: [28.6, 3.8])
    #: DVL error states estimated online, closed loop, with both updates (``dvlprob.nav.states``):
    #: ``scale_factor`` (eq. (eqn:7)'s common s: a beam reads (1 + s) times the beam of the true
    #: velocity), ``misalignment`` (three small angles of the DVL frame against ``dvl.mounting_deg``),
    #: ``beam_bias`` (one per beam; needs ``ekf.update=beams``), ``time_offset`` (the DVL's clock
    #: offset left after the epochs' own; H from the INS's body acceleration). Empty: the 12-state filter.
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
    #: DVL clock offset left after the epochs' own (``data.dvl_time_offsets``): P0 std 1 s (A-KIT's
    #: offsets lie in 0.5-1.5 s, PROVENANCE.md) and no random walk (a crystal clock drifts ~1e-5:
    #: 4 ms over a 400 s trajectory) [s, s/sqrt(s)].
    p0_time_offset_s: float = 1.0
    time_offset_rw_s_rts: float = 0.0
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
    #: ``none`` or ``rts``: a Rauch-Tung-Striebel smoother after the forward pass
    #: (``dvlprob.nav.smoother``): fixed-interval, or with ``nav.smoother_lag_s`` fixed-lag.
    smoother: str = "none"


def check(ekf: EKFConfig) -> None:
    """Names out of their lists, a DVL state the update cannot observe, a negative std, a vector
    of the wrong length: a ValueError that names the key."""
    one_of("ekf.update", ekf.update, EKF_UPDATES)
    one_of("ekf.smoother", ekf.smoother, SMOOTHERS)
    names("ekf.dvl_states", ekf.dvl_states, DVL_STATES)
    names("ekf.aiding", ekf.aiding, AIDS)
    if "beam_bias" in ekf.dvl_states and ekf.update != "beams":
        raise ValueError("ekf.dvl_states: beam_bias needs ekf.update=beams (the velocity update has no beams to "
                         f"bias), got ekf.update={ekf.update}")
    for key in NON_NEGATIVE:
        at_least(f"ekf.{key}", getattr(ekf, key), 0.0)
    positive = ["depth_std_m"] * ("depth" in ekf.aiding) + ["fix_std_m", "fix_interval_s"] * ("position_fix" in ekf.aiding)
    for key in positive:
        if not getattr(ekf, key) > 0:
            raise ValueError(f"ekf.{key} must be > 0 with ekf.aiding={list(ekf.aiding)}, got {getattr(ekf, key)}")
    if len(ekf.p0_attitude_deg) != 3 or not all(x >= 0 for x in ekf.p0_attitude_deg):
        raise ValueError(f"ekf.p0_attitude_deg must be three numbers >= 0 (roll, pitch, yaw); got {list(ekf.p0_attitude_deg)}")
    at_least("ekf.covariance_interval_s", ekf.covariance_interval_s, 0.0, strict=True)
    if ekf.gate_probability is not None and not 0.0 < ekf.gate_probability < 1.0:
        raise ValueError(f"ekf.gate_probability must lie in (0, 1) or be null; got {ekf.gate_probability!r}")
    for key in ("constraint_std_mps", "constraint_time_s"):
        value = getattr(ekf, key)
        if len(value) != 2 or not all(v > 0 for v in value):
            raise ValueError(f"ekf.{key} must be two positive numbers (body y, z), got {list(value)}")
