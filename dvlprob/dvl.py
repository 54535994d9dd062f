"""Janus DVL beam geometry, beam error model and least-squares velocity (paper eqs. (eqn:4)-(eqn:99)).

Shapes: N pings, 4 beams, 3 velocity axes (DVL frame = body frame here).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, NamedTuple

import numpy as np

from dvlprob.rotations import cross, euler_to_dcm

#: Beam pitch of the Snapir's DVL [deg]: the value the same authors' BeamsNet code uses.
DEFAULT_BEAM_PITCH_DEG = 20.0
#: Beams of a Janus DVL, and the fewest valid ones that determine a 3-D velocity.
N_BEAMS, MIN_BEAMS = 4, 3
#: A DVL's velocity resolution [m/s]: 1 mm/s, the Teledyne RDI Workhorse Navigator's. No DVL
#: velocity is known better; a measurement noise below it is the floor of the filter's R
#: (``dvlprob.nav.update.floored_covariance``) and of the calibration's residual scale.
VELOCITY_RESOLUTION_MPS = 0.001


def janus_matrix(theta_deg: float = DEFAULT_BEAM_PITCH_DEG) -> np.ndarray:
    """Beam transformation matrix T, eqs. (eqn:4)-(eqn:6): ``v_beam = T v_dvl``.

    Row i is ``b_i = [cos psi_i sin theta, sin psi_i sin theta, cos theta]`` with beam yaw
    ``psi_i = (i - 1) 90 deg + 45 deg`` (eq. (eqn:5)). Returns T of shape (4, 3).
    """
    if not 0.0 < theta_deg < 90.0:
        raise ValueError(f"a Janus beam pitch lies in (0, 90) deg, got {theta_deg}")
    psi = np.deg2rad(45.0 + 90.0 * np.arange(N_BEAMS))
    th = np.deg2rad(theta_deg)
    return np.stack([np.cos(psi) * np.sin(th), np.sin(psi) * np.sin(th), np.full(4, np.cos(th))], 1)


#: How far a given beam direction's norm may be from 1 (a vehicle file's rounding).
UNIT_TOLERANCE = 1e-6


def beam_matrix(beam_pitch_deg: float = DEFAULT_BEAM_PITCH_DEG, beam_unit_vectors=None) -> np.ndarray:
    """The DVL's beam matrix T (4, 3), eq. (eqn:4): the rows of ``beam_unit_vectors`` (the beams'
    unit vectors in the DVL frame, FRD, one row per beam in the log's beam order: a recorded DVL's
    own geometry, ``dvl.beam_unit_vectors``), else the Janus matrix of ``beam_pitch_deg``
    (``janus_matrix``). A row that is not a unit vector, or beams that do not span 3-D, is a
    ValueError."""
    if beam_unit_vectors is None:
        return janus_matrix(beam_pitch_deg)
    T = np.asarray(beam_unit_vectors, dtype=float)
    if T.shape != (N_BEAMS, 3):
        raise ValueError(f"dvl.beam_unit_vectors must be {N_BEAMS} rows of 3, got shape {T.shape}")
    norms = np.linalg.norm(T, axis=1)
    if np.any(np.abs(norms - 1.0) > UNIT_TOLERANCE):
        raise ValueError(f"dvl.beam_unit_vectors: every row must be a unit vector, norms {np.round(norms, 6).tolist()}")
    if np.linalg.matrix_rank(T) < 3:
        raise ValueError("dvl.beam_unit_vectors: the beams do not span 3-D (rank < 3)")
    return T


def simulate_beams(
    v: np.ndarray,
    bias: float | np.ndarray,
    scale: float | np.ndarray,
    noise_std: float,
    rng: np.random.Generator,
    T: np.ndarray | None = None,
    C_rel: np.ndarray | None = None,
    beam_scale: np.ndarray | None = None,
    noise_speed_coeff: float = 0.0,
) -> np.ndarray:
    """Beam measurements with errors: eq. (eqn:7), ``T [v (1 + s)] + b + n``, and the DVL error
    scenarios beyond it,

        v_beam,i = (1 + k_i) b_i^T C_rel v (1 + s) + b_i + (sigma + c |v|) n_i

    with C_rel the DVL's true mounting against the configured one (v is in the configured DVL
    frame; ``relative_mounting``), k_i a scale error per beam (a transducer's beam-angle error)
    and beam noise whose std grows with the speed, n_i ~ N(0, 1).

    Args:
        v: velocity in the configured DVL frame, (N, 3) [m/s].
        bias: beam bias b, scalar (all four beams) or (4,) [m/s].
        scale: scale factor s, scalar (all axes) or (3,) [-].
        noise_std: white-noise std sigma of n per beam [m/s].
        rng: seeded generator for n (the same draws whatever the scenario).
        T: beam matrix (4, 3); default ``janus_matrix()``.
        C_rel: true against configured DVL frame (3, 3); default the identity.
        beam_scale: per-beam scale errors k (4,) [-]; default zero.
        noise_speed_coeff: c [1/1], the noise std's growth with the speed.

    Returns:
        Beam velocities, (N, 4) [m/s].
    """
    v = np.asarray(v, dtype=float)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"velocity must have shape (N, 3), got {v.shape}")
    T = janus_matrix() if T is None else T
    b = np.broadcast_to(np.asarray(bias, dtype=float), (4,))
    s = np.broadcast_to(np.asarray(scale, dtype=float), (3,))
    k = np.zeros(4) if beam_scale is None else np.asarray(beam_scale, dtype=float)
    C = np.eye(3) if C_rel is None else C_rel
    std = noise_std + noise_speed_coeff * np.linalg.norm(v, axis=1, keepdims=True)
    return (1.0 + k) * ((v * (1.0 + s)) @ C.T @ T.T) + b + std * rng.standard_normal((v.shape[0], 4))


def relative_mounting(true_mounting_deg, mounting_deg) -> np.ndarray:
    """C_rel = C_b^d,true (C_b^d)^T: a velocity in the configured DVL frame into the true one.
    For small angles and a zero configured mounting, ``I - [delta x]`` with delta the true
    mounting's (roll, pitch, yaw) [rad]: the EKF's misalignment state (``nav.measurements``)."""
    return mounting_dcm(true_mounting_deg) @ mounting_dcm(mounting_deg).T


@dataclass(frozen=True)
class BeamError:
    """The error a DVL's beams are made with (``simulate_beams``): eq. (eqn:7)'s ``bias`` b and
    ``scale`` s, the white noise std sigma [m/s] and the scenarios beyond it (the true mounting
    against the configured one ``C_rel`` (3, 3), the per-beam scale errors ``beam_scale`` k (4,),
    the speed-dependent noise ``noise_speed_coeff`` c), at the beam geometry ``T`` (4, 3)."""

    bias: float | np.ndarray
    scale: float | np.ndarray
    noise_std: float
    T: np.ndarray
    C_rel: np.ndarray
    beam_scale: np.ndarray
    noise_speed_coeff: float

    def simulate(self, v: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The beams (N, 4) of the velocities v (N, 3): ``simulate_beams`` with this error."""
        return simulate_beams(v, self.bias, self.scale, self.noise_std, rng, self.T, self.C_rel, self.beam_scale,
                              self.noise_speed_coeff)


@dataclass(frozen=True)
class MissingBeams:
    """Which beams go missing (``drop_beams``): each with ``probability``, the 1-based ``dead``
    beams throughout, every beam in each ``[start_s, duration_s]`` of ``outages``."""

    probability: float = 0.0
    dead: tuple[int, ...] = ()
    outages: tuple[tuple[float, float], ...] = ()

    def apply(self, beams: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``drop_beams`` of beams (N, 4) at times t (N,) [s]: a copy with the missing ones NaN."""
        return drop_beams(beams, t, self.probability, list(self.dead), [list(o) for o in self.outages], rng)


def solvable_patterns(valid: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Each distinct pattern of valid beams (4,) with at least MIN_BEAMS of them, and which pings
    (N,) have it: ``valid (N, 4) bool``."""
    patterns, inverse = np.unique(valid, axis=0, return_inverse=True)
    for p, pattern in enumerate(patterns):
        if pattern.sum() >= MIN_BEAMS:
            yield pattern, inverse.ravel() == p


class LSSolution(NamedTuple):
    """Least-squares DVL velocity: ``velocity`` (N, 3), NaN where fewer than 3 beams were valid,
    and ``n_insufficient``, how many such pings there were."""

    velocity: np.ndarray
    n_insufficient: int


def least_squares(beams: np.ndarray, T: np.ndarray, mask: np.ndarray | None = None) -> LSSolution:
    """LS velocity, eqs. (eqn:8)-(eqn:99): ``v = (T^T T)^-1 T^T v_beam`` over the valid beams.

    Args:
        beams: beam velocities, (N, 4) [m/s]; a NaN beam counts as invalid.
        T: beam matrix, (4, 3).
        mask: valid beams, (N, 4) bool; default all (non-NaN) beams.

    Returns:
        ``LSSolution``; each distinct validity pattern is solved with the pseudo-inverse of the
        rows of T it keeps, so any 3 of 4 beams determine the velocity.
    """
    beams = np.asarray(beams, dtype=float)
    if beams.ndim != 2 or beams.shape[1] != T.shape[0]:
        raise ValueError(f"beams must have shape (N, {T.shape[0]}), got {beams.shape}")
    valid = ~np.isnan(beams)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != beams.shape:
            raise ValueError(f"mask must have the shape of beams {beams.shape}, got {mask.shape}")
        valid &= mask
    if valid.all():  # the common case, without the pattern search
        return LSSolution(beams @ np.linalg.solve(T.T @ T, T.T).T, 0)
    velocity = np.full((beams.shape[0], T.shape[1]), np.nan)
    for pattern, rows in solvable_patterns(valid):
        velocity[rows] = beams[rows][:, pattern] @ np.linalg.pinv(T[pattern]).T
    return LSSolution(velocity, int(np.isnan(velocity[:, 0]).sum()))


def ls_covariance(beams: np.ndarray, T: np.ndarray, noise_std: float) -> np.ndarray:
    """The LS error covariance of each ping for white beam noise, ``noise_std^2 (T_p^T T_p)^-1``
    over the rows T_p of its received (finite) beams (eq. (eqn:99)); NaN with fewer than 3.
    ``(N, 4) -> (N, 3, 3)``."""
    valid = np.isfinite(np.asarray(beams, dtype=float))
    cov = np.full((len(valid), T.shape[1], T.shape[1]), np.nan)
    for pattern, rows in solvable_patterns(valid):
        cov[rows] = noise_std**2 * np.linalg.inv(T[pattern].T @ T[pattern])
    return cov


def drop_beams(beams: np.ndarray, t: np.ndarray, missing_prob: float, dead_beams: list[int],
               outages: list[list[float]], rng: np.random.Generator) -> np.ndarray:
    """Missing beams as NaN: each beam of each ping independently with ``missing_prob``, the
    1-based ``dead_beams`` throughout, and all beams during each ``[start_s, duration_s]`` outage
    (times t (N,) [s], from the trajectory's start). ``(N, 4) -> (N, 4)``, a copy."""
    if not 0.0 <= missing_prob <= 1.0:
        raise ValueError(f"dvl.missing_beam_prob must lie in [0, 1], got {missing_prob}")
    bad = [b for b in dead_beams if not 1 <= b <= beams.shape[1]]
    if bad:
        raise ValueError(f"dvl.dead_beams must be beam numbers 1-{beams.shape[1]}, got {list(dead_beams)}")
    missing = rng.random(beams.shape) < missing_prob
    missing[:, [b - 1 for b in dead_beams]] = True
    for outage in outages:
        start = t[0] + outage[0]
        missing[(t >= start) & (t < start + outage[1])] = True
    return np.where(missing, np.nan, beams)


def mounting_dcm(mounting_deg) -> np.ndarray:
    """C_b^d, body to DVL frame, from the DVL frame's (roll, pitch, yaw) in the body frame [deg]."""
    return euler_to_dcm(np.deg2rad(np.asarray(mounting_deg, dtype=float))).T


def velocity_at_dvl(v_body: np.ndarray, w_ib: np.ndarray, lever_arm, C_bd: np.ndarray) -> np.ndarray:
    """What the DVL measures: the velocity of its own point in its frame,
    ``C_b^d (v^b + w_ib^b x l)``. ``(..., 3), (..., 3) -> (..., 3)``."""
    return (np.asarray(v_body) + cross(np.asarray(w_ib, dtype=float), np.asarray(lever_arm, dtype=float))) @ C_bd.T
