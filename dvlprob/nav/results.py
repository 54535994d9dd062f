"""What the filter gives: its state at each DVL epoch (``Epoch``, one step of
``dvlprob.nav.ekf.INSDVLFilter``), a run's epochs as arrays (``EKFResult``) and a navigation
solution (``Solution``, the filter's or the smoother's)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dvlprob.nav.ins import NavState
from dvlprob.nav.states import StateLayout
from dvlprob.rotations import dcm_to_euler

#: What happened to a measurement: used in full (a velocity, or 3-4 beams), used with 1-2 beams
#: (``partial``), used with no DVL beam (``constraint``: the motion constraint alone), nothing
#: usable (``nan``), an invalid R, rejected by the gate.
STATUSES = ("updated", "partial", "constraint", "nan", "bad_R", "gated")

@dataclass
class Solution:
    """A navigation solution at the measurement epochs: t (E,), which measurement each epoch
    updated with ``ping`` (E,) (its index in the filter's input, the DVL sample), pos (E, 3), v_ned (E, 3), euler
    (E, 3) [rad] and C (E, 3, 3), b_a (E, 3), b_g (E, 3), the DVL calibration estimates ``dvl``
    (E, 9) = [s, phi (3) [rad], beta (4) [m/s], tau [s]] (zero where not estimated) and P (E, n, n): the
    filter's (``EKFResult``) or the smoother's (``dvlprob.nav.smoother``)."""

    t: np.ndarray
    ping: np.ndarray
    pos: np.ndarray
    v_ned: np.ndarray
    euler: np.ndarray
    C: np.ndarray
    b_a: np.ndarray
    b_g: np.ndarray
    dvl: np.ndarray
    P: np.ndarray

    @classmethod
    def of(cls, epochs: list[Epoch], n: int) -> "Solution":
        """Epochs (E) of an n-state filter as a solution (a smoother's, ``FixedLagSmoother``)."""
        return Solution(**solution_fields(epochs, n))


def stacked(epochs: list[Epoch], key: str, shape: tuple[int, ...]) -> np.ndarray:
    """The field ``key`` of each epoch as one array, (E, *shape)."""
    return np.array([getattr(e, key) for e in epochs]).reshape(-1, *shape)


def solution_fields(epochs: list[Epoch], n: int) -> dict[str, np.ndarray]:
    """``Solution``'s fields of the epochs (E) of an n-state filter."""
    bias, C = stacked(epochs, "b", (6,)), stacked(epochs, "C", (3, 3))
    return {"t": np.array([e.t for e in epochs], dtype=float), "ping": np.array([e.ping for e in epochs], dtype=int),
            "pos": stacked(epochs, "pos", (3,)), "v_ned": stacked(epochs, "v_ned", (3,)), "euler": dcm_to_euler(C),
            "C": C, "b_a": bias[:, :3], "b_g": bias[:, 3:], "dvl": stacked(epochs, "dvl", (9,)),
            "P": stacked(epochs, "P", (n, n))}


@dataclass
class Epoch:
    """The filter at one DVL epoch, after its updates: time t [s], the DVL sample ``ping`` it
    updated with, the nominal state (pos (3,) as (lat, lon, h), v_ned (3,), C (3, 3) = C_b^n, the
    IMU biases b (6,) = [b_a, b_g], the DVL calibration ``dvl`` (9,), as ``Solution``) and P (n, n);
    what happened to the DVL measurement (``status``, the beams it used, its NIS and degrees of
    freedom ``dof``) and the aiding updates applied (``aids``, by name); and what a smoother needs:
    P before the updates ``P_prior``, the window's ``Phi`` and the correction ``dx`` fed back."""

    t: float
    ping: int
    pos: np.ndarray
    v_ned: np.ndarray
    C: np.ndarray
    b: np.ndarray
    dvl: np.ndarray
    P: np.ndarray
    status: str
    beams: int
    nis: float
    dof: int
    P_prior: np.ndarray
    Phi: np.ndarray
    dx: np.ndarray
    aids: tuple[str, ...] = ()
    #: This epoch's measurements whose R the filter floored (``dvlprob.nav.update.floored_covariance``),
    #: and DVL updates it fused at the gate's bound after the gate's timeout (``INSDVLFilter.step``).
    floored: int = 0
    softened: int = 0

    @property
    def euler(self) -> np.ndarray:
        """Roll, pitch, yaw [rad], (3,)."""
        return dcm_to_euler(self.C)


@dataclass
class EKFResult(Solution):
    """The filter at each measurement epoch, after its updates (``Solution``), under ``layout``,
    and what happened to each DVL measurement: ``status`` (E,) in ``STATUSES``, the beams it used
    ``beams`` (E,) (3 for a velocity update), its normalised innovation squared ``nis`` (E,),
    ``dz^T S^-1 dz`` (NaN where no innovation was formed) and the innovation's degrees of
    freedom ``dof`` (E,); the aiding updates applied (``counts``: ``depth``, ``position_fix``) and,
    where there were any, the measurements whose R was floored (``floored_R``) and the DVL updates
    fused at the gate's bound after its timeout (``gate_timeout``).
    For the smoother: the start state, P before the epoch's updates ``P_prior`` (E, n, n), the
    window's transition ``Phi`` (E, n, n) (from the previous epoch, or the start) and the
    correction ``dx`` (E, n) fed back at the epoch."""

    status: np.ndarray
    beams: np.ndarray
    nis: np.ndarray
    dof: np.ndarray
    layout: StateLayout
    start: NavState
    P_prior: np.ndarray
    Phi: np.ndarray
    dx: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)

    @classmethod
    def of(cls, epochs: list[Epoch], layout: StateLayout, start: NavState) -> "EKFResult":
        """The epochs of one run as arrays (E epochs)."""
        n = layout.n
        status = np.array([e.status for e in epochs], dtype=str)
        aids: dict[str, int] = {}
        for e in epochs:
            for name in e.aids:
                aids[name] = aids.get(name, 0) + 1
        beams = np.array([e.beams for e in epochs], dtype=int)
        for name, count in (("floored_R", sum(e.floored for e in epochs)),
                            ("gate_timeout", sum(e.softened for e in epochs))):
            if count:
                aids[name] = count
        return cls(**solution_fields(epochs, n), status=status, beams=beams,
                   nis=np.array([e.nis for e in epochs], dtype=float), dof=np.array([e.dof for e in epochs], dtype=int),
                   layout=layout, start=start, P_prior=stacked(epochs, "P_prior", (n, n)), Phi=stacked(epochs, "Phi", (n, n)),
                   dx=stacked(epochs, "dx", (n,)),
                   counts={**{s: int((status == s).sum()) for s in STATUSES}, "beams_used": int(beams.sum()), **aids})
