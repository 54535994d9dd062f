"""The error state of the INS/DVL filter as data, and the nominal state its feedback corrects.

``StateLayout`` names the blocks of the error state dx, in order, with each one's size, initial
std (P0) and process-noise density (Qc). The paper's filter (eq. (eqn:dx)) is the four core blocks

    dx = [dv^n (3), psi^n (3), db_a (3), db_g (3)]                                    (12)

and the configuration adds, in this order (``ekf.aiding``, ``ekf.dvl_states``):

    dp^n (3)   position error [m, NED] (any aiding sensor)
    ds   (1)   DVL scale factor error (eq. (eqn:7)'s s)
    dphi (3)   DVL frame misalignment error [rad]: C_b^d = Exp(-[phi x]) C_b^d(configured)
    dbeta (4)  beam bias error [m/s]
    dtau (1)   DVL clock offset error [s]: the DVL sample stamped t measures at t + d, and the
               filter updates at t + d0 (``DVLData.epochs``); tau = d - d0 is what is left

(24 states with all of them). Every error is estimate minus truth (``dvlprob.nav.ekf``). Each
block's process noise is white with a diagonal spectral density: the IMU's velocity and angle
random walks for dv and psi, the bias random walks for the biases and the DVL states, none for
dp (its error is the integral of dv).

``FilterState`` is the nominal state that the closed-loop feedback corrects: the INS solution,
the accumulated IMU bias estimates and the DVL calibration estimates (``DVLCalibration``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dvlprob.earth import geodetic_offset
from dvlprob.nav.ins import NavState
from dvlprob.rotations import rotvec_to_dcm

#: The paper's 12 error states (eq. (eqn:dx)).
CORE = ("v", "psi", "b_a", "b_g")
#: Sizes of the optional blocks (the DVL states by their ``ekf.dvl_states`` names).
SIZES = {"p": 3, "scale_factor": 1, "misalignment": 3, "beam_bias": 4, "time_offset": 1}
#: Element labels of each block, for the output columns.
LABELS = {"v": ("v_north", "v_east", "v_down"), "psi": ("roll", "pitch", "yaw"),
          "b_a": ("b_a_x", "b_a_y", "b_a_z"), "b_g": ("b_g_x", "b_g_y", "b_g_z"),
          "p": ("p_north", "p_east", "p_down"), "scale_factor": ("scale_factor",),
          "misalignment": ("mis_roll", "mis_pitch", "mis_yaw"), "beam_bias": tuple(f"beam_bias_{i}" for i in range(1, 5)),
          "time_offset": ("time_offset",)}


@dataclass(frozen=True)
class Block:
    """One named block of the error state: its size, the initial std of each element (SI) and
    the spectral density of the white noise that drives each element (SI per sqrt(s); 0: none)."""

    name: str
    p0_std: tuple[float, ...]
    density: tuple[float, ...]

    @property
    def size(self) -> int:
        return len(self.p0_std)


def block(name: str, p0_std, density) -> Block:
    """The block ``name`` (a key of ``LABELS``) with each element's P0 std and noise density, each
    a number or one per element (SI)."""
    size = len(LABELS[name])
    return Block(name, tuple(np.broadcast_to(np.asarray(p0_std, dtype=float), (size,))),
                 tuple(np.broadcast_to(np.asarray(density, dtype=float), (size,))))


@dataclass(frozen=True)
class StateLayout:
    """The blocks of the error state in order. ``layout["v"]`` is a block's slice. Made from the
    ``ekf`` group by ``dvlprob.build.state_layout``, or from blocks (``block``)."""

    blocks: tuple[Block, ...]
    slices: dict[str, slice] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        ends = np.cumsum([0] + [b.size for b in self.blocks])
        object.__setattr__(self, "slices", {b.name: slice(int(a), int(e)) for b, a, e in zip(self.blocks, ends, ends[1:])})

    @property
    def n(self) -> int:
        return sum(b.size for b in self.blocks)

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]

    def __contains__(self, name: str) -> bool:
        return name in self.slices

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.blocks)

    @property
    def labels(self) -> tuple[str, ...]:
        """One label per element, in order (``v_north``, ..., ``beam_bias_4``)."""
        return tuple(label for b in self.blocks for label in LABELS[b.name])

    @property
    def P0(self) -> np.ndarray:
        """Initial covariance, diag(p0_std^2). ``(n, n)``."""
        return np.diag(np.square(np.concatenate([b.p0_std for b in self.blocks])))

    @property
    def Qc(self) -> np.ndarray:
        """Spectral density of the process noise, diag(density^2). ``(n, n)``."""
        return np.diag(np.square(np.concatenate([b.density for b in self.blocks])))

    def matrix(self, rows: int, parts: dict[str, np.ndarray]) -> np.ndarray:
        """A ``(rows, n)`` matrix with each part ``(rows, size)`` in its block's columns; parts of
        blocks this layout does not have are left out (a model's Jacobian with respect to states
        the filter does not estimate)."""
        M = np.zeros((rows, self.n))
        for name, part in parts.items():
            if name in self.slices:
                M[:, self.slices[name]] = part
        return M


@dataclass
class DVLCalibration:
    """Nominal values of the DVL error states (zero when not estimated): scale factor s, the DVL
    frame's misalignment phi (3,) [rad], the beam biases (4,) [m/s] and the clock offset tau [s]
    left after the epochs' own."""

    scale: float = 0.0
    misalignment: np.ndarray = field(default_factory=lambda: np.zeros(3))
    beam_bias: np.ndarray = field(default_factory=lambda: np.zeros(4))
    time_offset: float = 0.0

    def vector(self) -> np.ndarray:
        """``[s, phi (3), beta (4), tau]``, (9,)."""
        return np.concatenate([[self.scale], self.misalignment, self.beam_bias, [self.time_offset]])

    @classmethod
    def from_vector(cls, x: np.ndarray) -> "DVLCalibration":
        """The inverse of ``vector``."""
        return cls(float(x[0]), x[1:4].copy(), x[4:8].copy(), float(x[8]))


#: Where each DVL state sits in ``DVLCalibration.vector``.
DVL_VECTOR = {"scale_factor": slice(0, 1), "misalignment": slice(1, 4), "beam_bias": slice(4, 8),
              "time_offset": slice(8, 9)}


@dataclass(frozen=True)
class IMUSample:
    """The corrected IMU at an epoch, what the measurement models need besides the state: body
    rate w_ib^b (3,) [rad/s] less the filter's gyro bias estimate, and the body velocity's rate of
    change dv^b/dt (3,) [m/s^2] from the INS around the epoch (``Window.body_acceleration``;
    None when the filter has no clock-offset state, the only model that reads it)."""

    w: np.ndarray
    a: np.ndarray | None


@dataclass
class FilterState:
    """What the closed-loop filter corrects: the INS solution ``nav``, the accumulated IMU bias
    estimates ``imu_bias`` (6,) = [b_a, b_g] and the DVL calibration ``dvl``, under ``layout``."""

    nav: NavState
    layout: StateLayout
    imu_bias: np.ndarray = field(default_factory=lambda: np.zeros(6))
    dvl: DVLCalibration = field(default_factory=DVLCalibration)

    def corrected(self, gyro: np.ndarray, a_body: np.ndarray | None) -> IMUSample:
        """The epoch's IMU: a gyro sample (3,) less the bias estimate, and dv^b/dt (3,) or None."""
        return IMUSample(gyro - self.imu_bias[3:], a_body)

    def correct(self, dx: np.ndarray) -> None:
        """Feed an error estimate dx (n,) back (estimate minus truth, so it is subtracted):
        ``v -= dv``, ``C_b^n = (I - [psi x]) C_hat`` (kept a rotation), ``b -= db``, the
        position by ``dp`` [m, NED], the DVL calibration by its errors."""
        L, nav = self.layout, self.nav
        nav.v = nav.v - dx[L["v"]]
        nav.C = rotvec_to_dcm(-dx[L["psi"]]) @ nav.C
        self.imu_bias = self.imu_bias - np.concatenate([dx[L["b_a"]], dx[L["b_g"]]])
        if "p" in L:
            nav.pos = nav.pos - geodetic_offset(nav.pos, dx[L["p"]])
        if "scale_factor" in L:
            self.dvl.scale -= float(dx[L["scale_factor"]][0])
        if "misalignment" in L:
            self.dvl.misalignment = self.dvl.misalignment - dx[L["misalignment"]]
        if "beam_bias" in L:
            self.dvl.beam_bias = self.dvl.beam_bias - dx[L["beam_bias"]]
        if "time_offset" in L:
            self.dvl.time_offset -= float(dx[L["time_offset"]][0])
